"""write_dataset -> load_dataset is bit-exact; writes are atomic; the CLI."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from lsdjax.data import (
    Dataset,
    DropTest,
    QuasiStaticTest,
    RecordingError,
    load_dataset,
    load_truth,
    write_dataset,
)
from lsdjax.data import _writer
from lsdjax.data._example import example_drop, example_quasi_static


def awkward(n: int, seed: int, scale: float, positive: bool = False) -> np.ndarray:
    """Floats that stress text round trips: full-precision mantissas, tiny and
    huge exponents, -0.0, subnormals."""
    rng = np.random.default_rng(seed)
    x = np.clip(scale * rng.standard_normal(n) / 4, -scale, scale) * 10.0 ** rng.integers(-12, 1, n)
    x[:5] = [0.0, -0.0, 5e-324, 1 / 3, scale * (1 - 2**-52)]
    if positive:
        x = np.abs(x)
    return x


def campaign() -> list[QuasiStaticTest | DropTest]:
    n = 300
    t_qs = np.cumsum(np.full(n, 1 / 30.0)) - 1 / 30.0
    qs = QuasiStaticTest.new(
        "qs-d1", 1, t_qs, awkward(n, 1, 0.1, positive=True), awkward(n, 2, 9e5),
        speed_m_s=2.0e-4, sample_rate_hz=30.0, temperature_K=293.15, notes="run with \"quotes\" and é",
        repeat=3, extra={"rig": "A", "gains": [1.0, 2.5e-7], "cal": {"date": "2024-05-01", "ok": True}},
        extra_columns={"oil_temp_C": awkward(n, 3, 40.0), 'load "cell", 2': awkward(n, 4, 1.0)},
    )
    m = 400
    t = np.arange(m) / 5000.0
    drop = DropTest.new(
        "drop-c1", 1, 0.04, t,
        {k: awkward(m, 10 + k, 0.2, positive=True) for k in (1, 2, 3, 4)},
        main_force_N={k: awkward(m, 20 + k, 5e5) for k in (1, 2, 3, 4)},
        aux_force_N={k: awkward(m, 30 + k, 1e5) for k in (1, 2, 3, 4)},
        accel_m_s2=awkward(m, 40, 100.0),
        sample_rate_hz=5000.0,
        extra_columns={"pressure_Pa_1": awkward(m, 41, 3e7)},
    )
    partial = example_drop(2, rows=120, dampers=(1, 3), aux=False, accel=False)
    return [qs, example_quasi_static(2, rows=64), drop, partial]


def bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


def assert_bit_exact(a: QuasiStaticTest | DropTest, b: QuasiStaticTest | DropTest) -> None:
    ca, cb = a.columns(), b.columns()
    assert list(ca) == list(cb)
    for name in ca:
        assert bits(ca[name]) == bits(cb[name]), f"{a.id}: {name} differs"


def test_round_trip_is_bit_exact(tmp_path):
    tests = campaign()
    out = write_dataset(
        tmp_path / "ds", "round-trip", "SYNTHETIC round trip", tests, synthetic=True,
        truth={"mean": {"air_content": np.float64(1.06e-3), "list": np.array([1.0, 2.0])}},
        extra_manifest={"operator": "bench", "rig": {"id": 7}},
    )
    assert out == tmp_path / "ds"
    ds = load_dataset(out)
    assert ds.name == "round-trip"
    assert ds.description == "SYNTHETIC round trip"
    assert ds.synthetic is True
    assert dict(ds.extra) == {"operator": "bench", "rig": {"id": 7}}
    assert len(ds.tests) == len(tests)
    for a, b in zip(tests, ds.tests):
        assert type(a) is type(b)
        assert_bit_exact(a, b)
        assert a == b
        for f in ("id", "file", "sample_rate_hz", "temperature_K", "notes", "repeat"):
            assert getattr(a, f) == getattr(b, f), f
        assert dict(a.extra) == dict(b.extra)
        assert a.missing_channels() == b.missing_channels()
    qs = ds.get("qs-d1")
    assert (qs.damper, qs.speed_m_s) == (1, 2.0e-4)
    assert qs.extra["cal"]["ok"] is True
    drop = ds.get("drop-c1")
    assert (drop.condition, drop.drop_height_m, drop.dampers) == (1, 0.04, (1, 2, 3, 4))
    assert drop.missing_channels() == ()
    assert ds.get("drop-c2").missing_channels() == ("aux_force_N_1", "aux_force_N_3", "accel_m_s2")
    assert ds == Dataset(name="round-trip", description="SYNTHETIC round trip", tests=tuple(tests),
                         synthetic=True, extra={"operator": "bench", "rig": {"id": 7}})
    assert load_truth(out) == {"mean": {"air_content": 1.06e-3, "list": [1.0, 2.0]}}
    manifest = tomllib.loads((out / "manifest.toml").read_text())
    assert manifest["format"] == "lsd-recordings/1" and manifest["synthetic"] is True
    assert manifest["tests"][2]["dampers"] == [1, 2, 3, 4]


def test_rewrite_of_a_read_dataset_is_identical(tmp_path):
    first = write_dataset(tmp_path / "a", "x", "real data", campaign(), synthetic=False)
    ds = load_dataset(first)
    second = write_dataset(tmp_path / "b", ds.name, ds.description, ds.tests, synthetic=ds.synthetic,
                           extra_manifest=ds.extra)
    for f in sorted(os.listdir(first)):
        assert (first / f).read_bytes() == (second / f).read_bytes(), f
    assert load_dataset(second).synthetic is False


# ------------------------------------------------------------------ refusals


def test_refuses_nan_and_leaves_nothing(tmp_path):
    bad = example_quasi_static(1, rows=20)
    force = bad.force_N.copy()
    force[7] = np.nan
    bad = QuasiStaticTest.new(bad.id, 1, bad.time_s, bad.stroke_m, force, speed_m_s=1e-4, sample_rate_hz=30.0)
    with pytest.raises(RecordingError) as info:
        write_dataset(tmp_path / "ds", "x", "d", [bad], synthetic=False)
    assert str(info.value) == "qs-d1.csv, line 9, column 'force_N': NaN is not a sample value"
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    "make_bad, where",
    [
        (lambda: example_quasi_static(1, rows=20, sample_rate_hz=30.0).__class__.new(
            "q", 1, np.arange(20) / 30.0, np.zeros(20), np.zeros(20), speed_m_s=-1.0, sample_rate_hz=30.0),
         "[[tests]] #1 key 'speed_m_s'"),
        (lambda: QuasiStaticTest.new("q", 0, np.arange(20) / 30.0, np.zeros(20), np.zeros(20),
                                     speed_m_s=1.0, sample_rate_hz=30.0), "[[tests]] #1 key 'damper'"),
        (lambda: QuasiStaticTest.new("q", 1, np.arange(20) / 30.0, np.zeros(20), np.zeros(20),
                                     speed_m_s=1.0, sample_rate_hz=31.0), "column 'time_s'"),
        (lambda: QuasiStaticTest.new("q", 1, np.arange(20) / 30.0, np.full(20, -0.01), np.zeros(20),
                                     speed_m_s=1.0, sample_rate_hz=30.0), "line 2, column 'stroke_m'"),
        (lambda: DropTest.new("d", 1, 0.04, np.arange(9) / 5e3, {1: np.zeros(9)}, sample_rate_hz=5e3,
                              dampers=(1, 2)), "line 1 (header)"),
        (lambda: DropTest.new("d", 1, 0.04, np.arange(9) / 5e3, {1: np.zeros(9)}, sample_rate_hz=5e3,
                              main_force_N={2: np.zeros(9)}, dampers=(1,)), "line 1, column 'main_force_N_2'"),
        (lambda: DropTest.new("d", 1, 0.04, np.arange(9) / 5e3, {}, sample_rate_hz=5e3,
                              main_force_N={2: np.zeros(9)}), "line 1 (header)"),
        (lambda: DropTest.new("d", 1, 0.0, np.arange(9) / 5e3, {1: np.zeros(9)}, sample_rate_hz=5e3),
         "[[tests]] #1 key 'drop_height_m'"),
        (lambda: DropTest.new("d", 1, 0.04, np.arange(1) / 5e3, {1: np.zeros(1)}, sample_rate_hz=5e3),
         "line 3"),
        (lambda: QuasiStaticTest.new("q", 1, np.arange(20) / 30.0, np.zeros(20), np.zeros(20), speed_m_s=1.0,
                                     sample_rate_hz=30.0, extra_columns={"a\nb": np.zeros(20)}), "line 1, column 4"),
    ],
)
def test_refuses_what_the_reader_refuses(tmp_path, make_bad, where):
    with pytest.raises(RecordingError) as info:
        write_dataset(tmp_path / "ds", "x", "d", [make_bad()], synthetic=False)
    assert where in info.value.where, str(info.value)
    assert os.listdir(tmp_path) == []


def test_refuses_bad_arguments(tmp_path):
    tests = [example_quasi_static(1, rows=10)]
    with pytest.raises(ValueError, match="SYNTHETIC"):
        write_dataset(tmp_path / "ds", "x", "made by the simulator", tests, synthetic=True)
    with pytest.raises(ValueError, match="synthetic"):
        write_dataset(tmp_path / "ds", "x", "real", tests, synthetic=False, truth={"a": 1})
    with pytest.raises(TypeError):
        write_dataset(tmp_path / "ds", "x", "real", tests)  # type: ignore[call-arg]  # synthetic is required
    with pytest.raises(ValueError, match="clashes"):
        write_dataset(tmp_path / "ds", "x", "real", tests, synthetic=False, extra_manifest={"format": "x"})
    with pytest.raises(RecordingError, match="no \\[\\[tests\\]\\]"):
        write_dataset(tmp_path / "ds", "x", "real", [], synthetic=False)
    dup = [example_quasi_static(1, rows=10), example_quasi_static(1, rows=10, file="other.csv")]
    with pytest.raises(RecordingError, match="duplicate id"):
        write_dataset(tmp_path / "ds", "x", "real", dup, synthetic=False)
    same_file = [example_quasi_static(1, rows=10), example_quasi_static(2, rows=10, file="qs_d1.csv")]
    with pytest.raises(RecordingError, match="already used"):
        write_dataset(tmp_path / "ds", "x", "real", same_file, synthetic=False)
    with pytest.raises(FileNotFoundError):
        write_dataset(tmp_path / "no" / "ds", "x", "real", tests, synthetic=False)
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------ atomicity


def test_existing_folder_needs_overwrite(tmp_path):
    tests = [example_quasi_static(1, rows=10)]
    out = write_dataset(tmp_path / "ds", "first", "d", tests, synthetic=False)
    with pytest.raises(FileExistsError):
        write_dataset(out, "second", "d", tests, synthetic=False)
    assert load_dataset(out).name == "first"
    write_dataset(out, "second", "d", [example_quasi_static(2, rows=12)], synthetic=False, overwrite=True)
    ds = load_dataset(out)
    assert ds.name == "second" and [t.id for t in ds] == ["qs-d2"]
    assert not (out / "qs_d1.csv").exists()  # the old dataset is gone, not merged
    assert sorted(os.listdir(tmp_path)) == ["ds"]


def test_overwrite_never_replaces_a_non_dataset_folder(tmp_path):
    folder = tmp_path / "home"
    folder.mkdir()
    (folder / "precious.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="not a dataset folder"):
        write_dataset(folder, "x", "d", [example_quasi_static(1, rows=10)], synthetic=False, overwrite=True)
    assert (folder / "precious.txt").read_text() == "keep me"
    empty = tmp_path / "empty"
    empty.mkdir()
    write_dataset(empty, "x", "d", [example_quasi_static(1, rows=10)], synthetic=False, overwrite=True)
    assert load_dataset(empty).name == "x"


def test_interrupted_write_leaves_no_dataset(tmp_path, monkeypatch):
    calls = []
    real = _writer._write_file

    def failing(path: Path, text: str) -> None:
        calls.append(path.name)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        real(path, text)

    monkeypatch.setattr(_writer, "_write_file", failing)
    with pytest.raises(OSError, match="No space"):
        write_dataset(tmp_path / "ds", "x", "d", campaign(), synthetic=False)
    assert len(calls) == 3
    assert os.listdir(tmp_path) == []  # neither the dataset nor its temporary sibling


def test_interrupted_overwrite_keeps_the_old_dataset(tmp_path, monkeypatch):
    out = write_dataset(tmp_path / "ds", "old", "d", [example_quasi_static(1, rows=10)], synthetic=False)
    before = {f: (out / f).read_bytes() for f in os.listdir(out)}

    def failing(path: Path, text: str) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(_writer, "_write_file", failing)
    with pytest.raises(KeyboardInterrupt):
        write_dataset(out, "new", "d", campaign(), synthetic=False, overwrite=True)
    assert {f: (out / f).read_bytes() for f in os.listdir(out)} == before
    assert os.listdir(tmp_path) == ["ds"]


# ------------------------------------------------------------------ command line


def run_cli_parallel(*arg_lists: list[str]) -> list[tuple[int, str, str]]:
    """Run ``python -m lsdjax.data ARGS`` for each list at once (each start
    imports the parent package, which is slow); (returncode, stdout, stderr)."""
    procs = [
        subprocess.Popen([sys.executable, "-m", "lsdjax.data", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
        for args in arg_lists
    ]
    results = []
    for p in procs:
        out, err = p.communicate(timeout=120)
        results.append((p.returncode, out, err))
    return results


def test_cli_check_exit_codes(tmp_path):
    good = write_dataset(tmp_path / "good", "cli-demo", "SYNTHETIC demo", campaign(), synthetic=True)
    bad = write_dataset(tmp_path / "bad", "cli-demo", "SYNTHETIC demo", campaign(), synthetic=True)
    text = (bad / "qs-d1.csv").read_text().split("\n")
    cells = text[16].split(",")
    cells[2] = ""  # line 17, column force_N
    text[16] = ",".join(cells)
    (bad / "qs-d1.csv").write_text("\n".join(text))

    (rc, out, err), (rc_bad, out_bad, err_bad) = run_cli_parallel(["check", str(good)], ["check", str(bad)])

    assert rc == 0, err
    assert "cli-demo" in out and "SYNTHETIC" in out
    for tid in ("qs-d1", "qs-d2", "drop-c1", "drop-c2"):
        assert tid in out
    assert "stroke 1-4, main 1-4, aux 1-4, accel" in out
    assert "drop-c2: aux_force_N_1, aux_force_N_3, accel_m_s2" in out
    assert "5000" in out and "300" in out  # a sample rate and a row count
    assert len(out.splitlines()) < 40

    assert rc_bad == 2
    assert out_bad == ""
    assert err_bad.strip().endswith("qs-d1.csv, line 17, column 'force_N': empty cell")
    assert len(err_bad.strip().splitlines()) == 1 and "Traceback" not in err_bad


def test_cli_in_process(tmp_path, capsys):
    from lsdjax.data.__main__ import main

    assert main(["check", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert "no such folder" in err and len(err.strip().splitlines()) == 1
    good = write_dataset(tmp_path / "good", "x", "d", [example_quasi_static(1, rows=10)], synthetic=False)
    assert main(["check", str(good)]) == 0
    out = capsys.readouterr().out
    assert "measured (not marked synthetic)" in out and "qs-d1" in out
    with pytest.raises(SystemExit) as info:
        main([])
    assert info.value.code == 2
