"""Parameter files: the paper's tables, lsd-params/1 round trip, refusals that name the key."""

import subprocess
import sys

import numpy as np
import pytest

import lsdjax as L  # noqa: E402
from lsdjax.data import load_dataset

from conftest import ROOT


def test_paper_tables(paper_set):
    assert sorted(paper_set.dampers) == [1, 2, 3, 4]
    d1 = paper_set.dampers[1]
    assert float(d1.air_content) == pytest.approx(1.06e-3)  # Table 4's 0.106 %, as a fraction
    mean = np.mean([float(paper_set.dampers[n].discharge_coefficient) for n in range(1, 5)])
    assert float(paper_set.mean.discharge_coefficient) == pytest.approx(mean, abs=1e-3)
    assert float(paper_set.constants.orifice_area_m2) == pytest.approx(18e-6)


def test_round_trip_keeps_everything(paper_set, tmp_path):
    path = tmp_path / "params.toml"
    L.save_parameter_set(paper_set, path)
    again = L.load_parameter_set(path)
    for n in range(1, 5):
        for name in L.IDENTIFIED:
            assert float(getattr(again.dampers[n], name)) == float(getattr(paper_set.dampers[n], name))
    assert again.extra["lsdjax"]["mean_std_dev"]["air_content"] == pytest.approx(1.08e-4)


def test_minimal_params_toml_is_accepted(tmp_path):
    """A params.toml with only the DATA_FORMAT keys (as another tool would write) loads with defaults."""
    text = (ROOT / "configs" / "paper.toml").read_text().split("\n[lsdjax.mean_std_dev]")[0]
    (tmp_path / "p.toml").write_text(text)
    pset = L.load_parameter_set(tmp_path / "p.toml")
    assert float(pset.constants.orifice_area_m2) == pytest.approx(18e-6)


@pytest.mark.parametrize(
    "edit,needle",
    [
        (("air_content = 1.06e-3", "air_content = 0.6", 1), "air_content"),
        (("discharge_coefficient = 0.651", "discharge_coefficient = 1.7", 1), "discharge_coefficient"),
        (("liquid_bulk_modulus_Pa = 9.74e8", "liquid_bulk_modulus_Pa = -1.0", 1), "liquid_bulk_modulus_Pa"),
        (("friction_threshold_m = 4.9e-4", "friction_threshold_m = nan", 1), "friction_threshold_m"),
        (("orifice_area_m2 = 18.0e-6", "orifice_area_m2 = 0.0", 1), "orifice_area_m2"),
        (("upper_mass_kg = 44.5", "upper_mass_kg = \"heavy\"", 1), "upper_mass_kg"),
        (('format = "lsd-params/1"', 'format = "lsd-params/9"', 1), "format"),
        (("stick_damping_N_s_m = 102.34\n", "", 1), "stick_damping_N_s_m"),
    ],
)
def test_bad_values_are_refused_by_name(tmp_path, edit, needle):
    old, new, count = edit
    text = (ROOT / "configs" / "paper.toml").read_text()
    assert old in text
    (tmp_path / "bad.toml").write_text(text.replace(old, new, count))
    with pytest.raises(L.ParameterError, match=needle):
        L.load_parameter_set(tmp_path / "bad.toml")


@pytest.mark.slow
def test_simulate_cli_writes_a_readable_dataset(tmp_path):
    out = tmp_path / "sim"
    r = subprocess.run([sys.executable, "-m", "lsdjax.simulate", "--out", str(out), "--conditions", "1", "--damper", "all"],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "touchdown_time_s" in r.stdout and "paper" in r.stdout
    ds = load_dataset(out)
    assert ds.synthetic
    drop = ds.drops()[0]
    assert drop.dampers == (1, 2, 3, 4) and drop.accel_m_s2 is not None
    # damper 4 (Cd 0.693) and damper 3 (Cd 0.637) give different forces
    assert np.max(np.abs(drop.main_force_N[4] - drop.main_force_N[3])) > 10.0
    assert (out / "overview.png").stat().st_size > 10_000


def test_simulate_cli_refuses_bad_config(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "configs" / "paper.toml").read_text().replace("air_content = 1.06e-3", "air_content = 5.0", 1))
    r = subprocess.run([sys.executable, "-m", "lsdjax.simulate", "--out", str(tmp_path / "x"), "--config", str(bad)],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 2
    assert "air_content" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()


BODY_MODE = "\n[lsdjax.effects.body_flexibility]\nmass_fraction = 0.2\nfrequency_hz = 31.5\ndamping_ratio = 0.05\n"


def test_simulate_carries_the_parameter_files_effects(tmp_path, capsys):
    """A params.toml with an [lsdjax.effects.NAME] table (as lsdjax.diagnose writes for the improved
    model) is simulated with that effect: here a 31.5 Hz body mode, which shows as a 31.5 Hz
    oscillation in the difference from the paper's model."""
    from lsdjax.catalogue import effects_of
    from lsdjax.simulate import main

    cfg = tmp_path / "improved.toml"
    cfg.write_text((ROOT / "configs" / "paper.toml").read_text() + BODY_MODE)
    assert effects_of(L.load_parameter_set(cfg)) == {
        "body_flexibility": {"mass_fraction": 0.2, "frequency_hz": 31.5, "damping_ratio": 0.05}}
    assert main(["--out", str(tmp_path / "with"), "--config", str(cfg), "--conditions", "1"]) == 0
    assert "body_flexibility (mass_fraction = 0.2" in capsys.readouterr().out
    assert main(["--out", str(tmp_path / "without"), "--conditions", "1"]) == 0
    with_, without = (load_dataset(tmp_path / k).drops()[0] for k in ("with", "without"))
    assert "body_flexibility" in load_dataset(tmp_path / "with").description
    diff = with_.accel_m_s2 - without.accel_m_s2
    assert np.std(diff) > 0.02 * np.max(np.abs(without.accel_m_s2))  # measured 0.97 m/s^2 against a 36.7 m/s^2 peak
    t = with_.time_s
    after = t > t[np.argmax(np.abs(diff) > 0.5)]  # from the touchdown on
    spec = np.abs(np.fft.rfft(diff[after] * np.hanning(after.sum())))
    f = np.fft.rfftfreq(after.sum(), t[1] - t[0])
    assert abs(f[np.argmax(spec)] - 31.5) < 3.0


@pytest.mark.parametrize("table, needle", [
    ("\n[lsdjax.effects.body_flexibilty]\nmass_fraction = 0.2\n", "unknown candidate effect 'body_flexibilty'"),
    ("\n[lsdjax.effects.body_flexibility]\nmass_fraction = 5.0\n", "mass_fraction = 5"),
    ("\n[lsdjax.effects.body_flexibility]\nmass = 0.2\n", "unknown parameter 'mass'"),
], ids=["unknown-effect", "out-of-range", "unknown-parameter"])
def test_simulate_refuses_bad_effects(tmp_path, capsys, table, needle):
    from lsdjax.simulate import main

    cfg = tmp_path / "bad.toml"
    cfg.write_text((ROOT / "configs" / "paper.toml").read_text() + table)
    assert main(["--out", str(tmp_path / "x"), "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert needle in err and "[lsdjax.effects]" in err and str(cfg) in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()
