"""Bad input of issue 18, each refused fast with one line naming the flag and the path.

Saved progress of another run is never discarded silently (open_checkpoints), an unusable
--out is found before any work, file arguments name their flag, measured data and foreign
files are never replaced by a simulation, misspelled parameter keys are named with the
nearest known name.  No test here simulates anything: where a command would, the
simulation is replaced by one that fails, which proves the refusal came first.
"""

import errno
import json
import shutil
import tomllib
from pathlib import Path

import jax
import pytest
import tomli_w

import lsdjax as L
from lsdjax import _cli
from lsdjax._cli import (
    check_dataset_out, finish_checkpoints, load_dataset_arg, load_parameter_set_arg, open_checkpoints,
)
from lsdjax.data import RecordingError, load_dataset, write_dataset
from lsdjax.data import _writer
from lsdjax.data._example import example_quasi_static
from lsdjax.errors import LsdjaxError, ParameterError, check_folder

from conftest import ROOT

PAPER = ROOT / "configs" / "paper.toml"
BUNDLED = ROOT / "data" / "synthetic-campaign"


def _read_only(monkeypatch, module):
    """Make every probe file in ``module`` fail as on a read-only file system (naming a temp file)."""

    def refuse(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system", "/somewhere/.lsdjax-probe-abc123")

    monkeypatch.setattr(module.tempfile, "NamedTemporaryFile", refuse)


# ------------------------------------------------------------------ checkpoints


def _saved_run(out: Path, options=("data", 1)) -> Path:
    ck = open_checkpoints(out, list(options), False, lambda m: None)
    (ck / "stage_qs.npz").write_bytes(b"progress")
    return ck


def test_unfinished_checkpoints_are_kept_and_the_refusal_says_what_to_pass(tmp_path):
    ck = _saved_run(tmp_path)
    with pytest.raises(LsdjaxError) as info:
        open_checkpoints(tmp_path, ["data", 1], False, lambda m: None)
    msg = str(info.value)
    assert str(ck) in msg and "--resume" in msg and "--fresh" in msg and "\n" not in msg
    with pytest.raises(LsdjaxError, match="other data or options") as info:
        open_checkpoints(tmp_path, ["data", 2], True, lambda m: None)
    assert "--fresh" in str(info.value)
    assert (ck / "stage_qs.npz").read_bytes() == b"progress"


def test_resume_with_the_same_options_continues(tmp_path):
    ck = _saved_run(tmp_path)
    said = []
    assert open_checkpoints(tmp_path, ["data", 1], True, said.append) == ck
    assert (ck / "stage_qs.npz").exists() and any("resuming" in m for m in said)


def test_fresh_discards_and_says_so(tmp_path):
    ck = _saved_run(tmp_path)
    said = []
    assert open_checkpoints(tmp_path, ["data", 2], False, said.append, fresh=True) == ck
    assert not (ck / "stage_qs.npz").exists()
    assert any("--fresh" in m and str(ck) in m for m in said)
    assert json.loads((ck / "meta.json").read_text())["done"] is False
    with pytest.raises(LsdjaxError, match="exclude each other"):
        open_checkpoints(tmp_path, ["data", 2], True, said.append, fresh=True)


def test_a_finished_run_is_replaced_without_fresh(tmp_path):
    ck = _saved_run(tmp_path)
    finish_checkpoints(ck)
    assert _cli.checkpoints_finished(ck)
    again = open_checkpoints(tmp_path, ["data", 1], True, lambda m: None)  # --resume still reuses it
    assert (again / "stage_qs.npz").exists() and not _cli.checkpoints_finished(again)
    finish_checkpoints(again)
    other = open_checkpoints(tmp_path, ["other", 3], False, lambda m: None)  # a new run, no flag needed
    assert not (other / "stage_qs.npz").exists()


def test_foreign_files_in_the_checkpoint_folder_are_kept(tmp_path):
    (tmp_path / ".checkpoints").mkdir()
    (tmp_path / ".checkpoints" / "mine.txt").write_text("x")
    with pytest.raises(LsdjaxError, match="meta.json"):
        open_checkpoints(tmp_path, ["a"], False, lambda m: None)
    assert (tmp_path / ".checkpoints" / "mine.txt").exists()


# ------------------------------------------------------------------ --out


def test_check_out_dir_creates_and_probes(tmp_path):
    out = check_folder(tmp_path / "a" / "b", "--out")
    assert out.is_dir() and list(out.iterdir()) == []  # the probe is gone
    (tmp_path / "file").write_text("x")
    with pytest.raises(LsdjaxError, match=r"^--out .*file: is a file, not a folder$"):
        check_folder(tmp_path / "file")
    with pytest.raises(LsdjaxError, match=r"^--out .*file/sub: cannot create the folder \(not a directory\)$"):
        check_folder(tmp_path / "file" / "sub")


def test_read_only_out_is_named_in_words(tmp_path, monkeypatch):
    _read_only(monkeypatch, _cli)
    with pytest.raises(LsdjaxError) as info:
        check_folder(tmp_path / "ro", "--out")
    assert str(info.value) == f"--out {tmp_path / 'ro'}: cannot write there (read-only file system)"
    with pytest.raises(LsdjaxError) as info:
        check_dataset_out(tmp_path / "ds", False, "--out")
    assert str(info.value) == f"--out {tmp_path / 'ds'}: cannot write there (read-only file system)"


def test_writer_names_the_folder_not_its_temporary_sibling(tmp_path, monkeypatch):
    def refuse(path, *a, **k):
        raise OSError(errno.EROFS, "Read-only file system", str(path))

    monkeypatch.setattr(_writer.os, "mkdir", refuse)
    with pytest.raises(_writer.DatasetWriteError) as info:
        write_dataset(tmp_path / "ds", "x", "d", [example_quasi_static(1, rows=10)], synthetic=False)
    msg = str(info.value)
    assert msg.startswith(str(tmp_path / "ds")) and "Read-only file system" in msg
    assert "partial" not in msg and "Errno" not in msg and isinstance(info.value, LsdjaxError)


# ------------------------------------------------------------------ --data, --params, --effects


def test_load_dataset_arg_names_the_flag(tmp_path):
    with pytest.raises(LsdjaxError) as info:
        load_dataset_arg(tmp_path / "nope", "--data")
    assert str(info.value) == f"--data {tmp_path / 'nope'}: no such folder"
    with pytest.raises(LsdjaxError) as info:
        load_dataset_arg(tmp_path)
    assert str(info.value) == f"--data {tmp_path}: no dataset there (no manifest.toml)"
    broken = tmp_path / "broken"
    shutil.copytree(BUNDLED, broken)
    (broken / "qs_d2.csv").write_text("time_s,stroke_m\n0.0,0.0\n")
    with pytest.raises(LsdjaxError) as info:
        load_dataset_arg(broken, "--data")
    err = info.value
    assert str(err).startswith(f"--data {broken}: qs_d2.csv")  # the reader's file, where and what follow
    assert isinstance(err.cause, RecordingError) and err.cause.file == "qs_d2.csv" and str(err).endswith(str(err.cause))
    assert load_dataset_arg(BUNDLED).synthetic


def test_load_parameter_set_arg_names_the_flag(tmp_path):
    with pytest.raises(ParameterError, match=r"^--params .*nope.toml: parameter file not found$"):
        load_parameter_set_arg(tmp_path / "nope.toml", "--params")
    with pytest.raises(ParameterError, match=r"^--baseline .*: is a folder, not a parameter file$"):
        load_parameter_set_arg(tmp_path, "--baseline")
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER.read_text().replace("upper_mass_kg = 44.5", "upper_mass_kgg = 44.5"))
    with pytest.raises(ParameterError) as info:
        load_parameter_set_arg(bad, "--config")
    assert str(info.value).startswith(f"--config {bad}: unknown key [lsdjax.vehicle] upper_mass_kgg")
    assert str(bad) not in str(info.value)[len(f"--config {bad}"):]  # the path once


def test_parse_effects_names_the_flag_and_the_nearest_effect():
    from lsdjax.catalogue import parse_effects

    with pytest.raises(ParameterError, match=r"^--effects 'body_flexibilty': unknown effect 'body_flexibilty' "
                                             r"\(did you mean body_flexibility\?\)$"):
        parse_effects("body_flexibilty")
    with pytest.raises(ParameterError, match="--effects.*'warp_drive'.*--list"):
        parse_effects("body_flexibility,warp_drive")
    assert parse_effects("body_flexibility") == ["body_flexibility"]


# ------------------------------------------------------------------ datasets: measured data, foreign files


def _measured(folder: Path) -> Path:
    return write_dataset(folder, "bench", "measured on the rig", [example_quasi_static(1, rows=10)], synthetic=False)


def test_measured_data_is_never_replaced_by_a_synthetic_dataset(tmp_path):
    ds = _measured(tmp_path / "real")
    before = {p.name: p.read_bytes() for p in ds.iterdir()}
    with pytest.raises(_writer.DatasetExistsError, match="measured data"):
        write_dataset(ds, "sim", "SYNTHETIC x", [example_quasi_static(1, rows=10)], synthetic=True, overwrite=True)
    with pytest.raises(LsdjaxError, match=r"^--out .*real holds measured data"):
        check_dataset_out(ds, True, "--out")
    assert {p.name: p.read_bytes() for p in ds.iterdir()} == before


def test_a_folder_with_other_files_is_never_replaced(tmp_path):
    ds = write_dataset(tmp_path / "sim", "s", "SYNTHETIC s", [example_quasi_static(1, rows=10)], synthetic=True)
    (ds / "notes.txt").write_text("mine")
    with pytest.raises(_writer.DatasetExistsError, match=r"not part of its dataset \(notes.txt\)"):
        write_dataset(ds, "s", "SYNTHETIC s", [example_quasi_static(2, rows=10)], synthetic=True, overwrite=True)
    assert (ds / "notes.txt").read_text() == "mine" and load_dataset(ds).tests[0].damper == 1


def test_overwrite_is_named_for_the_command_line_and_attachments_may_be_replaced(tmp_path):
    tests = [example_quasi_static(1, rows=10)]
    ds = write_dataset(tmp_path / "sim", "s", "SYNTHETIC s", tests, synthetic=True, attachments={"overview.png": b"1"})
    with pytest.raises(FileExistsError, match=r"--overwrite on the command line"):
        write_dataset(ds, "s", "SYNTHETIC s", tests, synthetic=True, attachments={"overview.png": b"2"})
    with pytest.raises(FileExistsError, match=r"overview.png"):  # not one of this write's files
        write_dataset(ds, "s", "SYNTHETIC s", tests, synthetic=True, overwrite=True)
    write_dataset(ds, "s", "SYNTHETIC s", tests, synthetic=True, overwrite=True, attachments={"overview.png": b"2"})
    assert (ds / "overview.png").read_bytes() == b"2" and sorted(p.name for p in tmp_path.iterdir()) == ["sim"]


# ------------------------------------------------------------------ simulate, synth: options and --out first


@pytest.fixture
def no_simulation(monkeypatch):
    """Any simulation fails the test: a refusal must come before it."""
    from lsdjax import simulate, synth

    def fail(*a, **k):
        raise AssertionError("simulated before refusing")

    monkeypatch.setattr(simulate, "build_campaign", fail)
    monkeypatch.setattr(synth, "simulate_campaign", fail)


@pytest.mark.parametrize("args, needle", [
    (["--conditions", "7"], "--conditions '7'"),
    (["--damper", "9"], "--damper '9'"),
    (["--config", "nope.toml"], "--config nope.toml: parameter file not found"),
], ids=["conditions", "damper", "config"])
def test_simulate_validates_options_before_touching_the_disk(tmp_path, capsys, no_simulation, args, needle):
    from lsdjax.simulate import main

    out = tmp_path / "new" / "sim"
    assert main(["--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not (tmp_path / "new").exists()


def test_simulate_refuses_an_unusable_out_before_simulating(tmp_path, capsys, monkeypatch, no_simulation):
    from lsdjax.simulate import main

    real = _measured(tmp_path / "real")
    (tmp_path / "file").write_text("x")
    assert main(["--out", str(real), "--overwrite"]) == 2
    assert "measured data" in capsys.readouterr().err and load_dataset(real).name == "bench"
    assert main(["--out", str(tmp_path / "file")]) == 2
    assert f"--out {tmp_path / 'file'} is a file" in capsys.readouterr().err
    sim = write_dataset(tmp_path / "sim", "s", "SYNTHETIC s", [example_quasi_static(1, rows=10)], synthetic=True)
    assert main(["--out", str(sim)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    _read_only(monkeypatch, _cli)
    assert main(["--out", str(tmp_path / "ro")]) == 2
    err = capsys.readouterr().err
    assert f"--out {tmp_path / 'ro'}: cannot write there (read-only file system)" in err and "probe" not in err


@pytest.mark.parametrize("args, needle", [
    (["--seed", "-1"], "--seed -1: expected an integer >= 0"),
    (["--noise", "force_N=-1"], "--noise"),
    (["--conceal", "body_flexibilty"], "--conceal 'body_flexibilty'"),
    (["--config", "nope.toml"], "--config nope.toml"),
], ids=["seed", "noise", "conceal", "config"])
def test_synth_validates_options_before_touching_the_disk(tmp_path, capsys, no_simulation, args, needle):
    from lsdjax.synth import main

    assert main(["--out", str(tmp_path / "new" / "c"), *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not (tmp_path / "new").exists()


def test_synth_refuses_measured_data_and_existing_folders_first(tmp_path, capsys, no_simulation):
    from lsdjax import synth

    real = _measured(tmp_path / "real")
    assert synth.main(["--out", str(real), "--overwrite"]) == 2
    assert "measured data" in capsys.readouterr().err
    with pytest.raises(FileExistsError, match="measured data"):  # the Python API checks first too
        synth.make_campaign(real, seed=1, overwrite=True)
    sim = write_dataset(tmp_path / "sim", "s", "SYNTHETIC s", [example_quasi_static(1, rows=10)], synthetic=True)
    with pytest.raises(FileExistsError, match="--overwrite"):
        synth.make_campaign(sim, seed=1)
    with pytest.raises(FileNotFoundError, match="parent folder"):
        synth.make_campaign(tmp_path / "no" / "c", seed=1)


# ------------------------------------------------------------------ parameter files: unknown keys


@pytest.mark.parametrize("old, new, needle", [
    ("upper_mass_kg = 44.5", "upper_mass_kgg = 44.5", "[lsdjax.vehicle] upper_mass_kgg (did you mean upper_mass_kg?)"),
    ("air_content = 1.06e-3", "air_contnet = 1.06e-3", "[damper.1] air_contnet (did you mean air_content?)"),
    ("orifice_area_m2 = 18.0e-6", "orifice_aera_m2 = 18.0e-6",
     "[lsdjax.damper_constants] orifice_aera_m2 (did you mean orifice_area_m2?)"),
    ("\n[mean]", "\n[maen]", "maen (did you mean mean?)"),
    ("\n[lsdjax.vehicle]", "\n[lsdjax.vehicel]", "[lsdjax] vehicel (did you mean vehicle?)"),
    ("\n[lsdjax.vehicle]", "\n[lsdjax.truck]", "[lsdjax] truck (its keys belong in [lsdjax.vehicle])"),
    ("bulk_modulus_slope = 0.68", "bulk_modulus_slop = 0.68",
     "[lsdjax.mean_std_dev] bulk_modulus_slop (did you mean bulk_modulus_slope?)"),
], ids=["vehicle", "damper", "constants", "mean-table", "tool-table", "moved-table", "std-dev"])
def test_unknown_keys_are_named_with_the_nearest_known_name(tmp_path, old, new, needle):
    text = PAPER.read_text()
    assert old in text
    (tmp_path / "p.toml").write_text(text.replace(old, new, 1))
    with pytest.raises(ParameterError) as info:
        L.load_parameter_set(tmp_path / "p.toml")
    assert needle in str(info.value) and "lacks required" not in str(info.value)


def test_every_unknown_key_is_named_at_once(tmp_path):
    text = PAPER.read_text().replace("upper_mass_kg = 44.5", "upper_mass_kgg = 44.5")
    (tmp_path / "p.toml").write_text(text + "\n[damper.1.std_error]\nair_contnet = 1e-5\n")
    msg = str(pytest.raises(ParameterError, L.load_parameter_set, tmp_path / "p.toml").value)
    assert "upper_mass_kgg" in msg and "[damper.1.std_error] air_contnet (did you mean air_content?)" in msg


def test_extension_tables_and_every_bundled_file_still_load(tmp_path):
    for path in sorted((ROOT / "configs").glob("*.toml")) + sorted((ROOT / "data").glob("*/params.toml")):
        L.load_parameter_set(path)
    truth = tomllib.loads((BUNDLED / "truth.toml").read_text())["parameters"]  # lsd-params/1 without its format
    (tmp_path / "truth.toml").write_text(tomli_w.dumps({"format": "lsd-params/1", **truth}))
    assert sorted(L.load_parameter_set(tmp_path / "truth.toml").dampers) == [1, 2, 3, 4]
    ext = PAPER.read_text() + '\n[othertool]\nanything = "kept"\n[lsdjax.fit]\nfuture_key = 3\n[lsdjax.sweep]\nn = 4\n'
    (tmp_path / "ext.toml").write_text(ext)
    pset = L.load_parameter_set(tmp_path / "ext.toml")
    assert pset.extra["othertool"] == {"anything": "kept"} and pset.extra["lsdjax"]["sweep"] == {"n": 4}


# ------------------------------------------------------------------ replace


def test_parameter_set_replace(paper_set):
    heavier = paper_set.replace(vehicle={"upper_mass_kg": 50.0})
    assert float(heavier.vehicle.upper_mass_kg) == 50.0 and float(paper_set.vehicle.upper_mass_kg) == 44.5
    assert heavier.dampers is paper_set.dampers
    cd = paper_set.replace_damper(2, discharge_coefficient=0.7)
    assert float(cd.dampers[2].discharge_coefficient) == 0.7 and float(paper_set.dampers[2].discharge_coefficient) == 0.664
    assert float(cd.dampers[1].discharge_coefficient) == float(paper_set.dampers[1].discharge_coefficient)
    assert float(paper_set.replace_damper("mean", air_content=2e-3).mean.air_content) == 2e-3
    assert paper_set.replace(source="x").source == "x"


@pytest.mark.parametrize("change, needle", [
    (lambda p: p.replace_damper(2, discharge_coefficient=1.7), "discharge_coefficient = 1.7 is outside"),
    (lambda p: p.replace_damper(2, discharge_coeficient=0.7), "'discharge_coeficient' (did you mean discharge_coefficient?)"),
    (lambda p: p.replace_damper(9, air_content=1e-3), "no [damper.9]"),
    (lambda p: p.replace(vehical={}), "'vehical' (did you mean vehicle?)"),
    (lambda p: p.replace(constants={"rod_diameter_m": 0.06}), "rod_diameter_m = 0.06 must be below"),
    (lambda p: p.replace(vehicle={"upper_mass_kg": "heavy"}), "upper_mass_kg = 'heavy' is not a number"),
    (lambda p: p.dampers[1].replace(air_content=-1.0), "DamperParams.air_content = -1.0 is outside"),
    (lambda p: p.parameters(1).replace(discharge_coeficient=0.6), "(did you mean discharge_coefficient?)"),
], ids=["range", "unknown-field", "no-damper", "unknown-table", "geometry", "not-a-number", "table", "parameters"])
def test_replace_refuses_by_name(paper_set, change, needle):
    with pytest.raises(ParameterError) as info:
        change(paper_set)
    assert needle in str(info.value)


def test_table_replace_is_traceable(paper_set):
    d = paper_set.dampers[1]
    f = jax.jit(lambda cd: d.replace(discharge_coefficient=cd).discharge_coefficient * 2.0)
    assert float(f(0.5)) == 1.0
    assert float(jax.grad(lambda cd: d.replace(discharge_coefficient=cd).discharge_coefficient ** 2)(0.5)) == 1.0
