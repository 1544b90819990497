"""`python -m lsdjax.fit` on the bundled synthetic campaign: recovery of the truth, RRMS, outputs, resume, the
joint refit, the Python API (every test here reads the suite's one shared fit; tests/test_fit_campaigns.py
fits other campaigns)."""

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

import lsdjax as L
from lsdjax.data import load_dataset, load_truth, rrms

from conftest import ROOT

BUNDLED = ROOT / "data" / "synthetic-campaign"
ENV = dict(os.environ, LSDJAX_JAX_CACHE=str(ROOT / ".jax_cache"))


from conftest import run_fit  # noqa: E402  (the session fixture ``fitted`` lives in conftest: test_diagnose uses it too)

# a full fit or diagnosis each: CI runs them, the fast tier (-m "not slow") skips them
pytestmark = pytest.mark.slow


def test_recovers_the_truth(fitted):
    out, _ = fitted
    truth = load_truth(BUNDLED)["parameters"]["damper"]
    got = L.load_parameter_set(out / "params.toml")
    for d in range(1, 5):
        t, g, se = truth[str(d)], got.dampers[d], got.std_error[d]
        for name, tol in (("air_content", 0.03), ("liquid_bulk_modulus_Pa", 0.03), ("bulk_modulus_slope", 0.03),
                          ("discharge_coefficient", 0.01), ("friction_rate_N_m", 0.30), ("friction_rate_slope_N_m_Pa", 0.30),
                          ("friction_threshold_m", 0.30)):
            assert abs(float(getattr(g, name)) / t[name] - 1) < tol, (d, name, float(getattr(g, name)), t[name])
        # calibrated for the local model's bias, the coefficient is within its standard error's reach of the truth
        cd = float(g.discharge_coefficient)
        assert abs(cd - t["discharge_coefficient"]) < 3 * se["discharge_coefficient"], (d, cd, se["discharge_coefficient"])
        # the stick damping is not identifiable at 0.2 mm/s: a large standard error that covers the truth
        c_fit, c_se = float(g.stick_damping_N_s_m), se["stick_damping_N_s_m"]
        assert c_se > 5 * c_fit and abs(c_fit - t["stick_damping_N_s_m"]) < 2 * c_se


def test_rrms_and_report(fitted):
    out, r = fitted
    report = (out / "report.md").read_text()
    assert "Table 4" in report and "Table 5" in report and "Table 6" in report and "SYNTHETIC" in report
    assert "stick_damping_N_s_m is not identifiable" in report
    for png in ("fig7_quasi_static.png", "fig10_local_damper.png", "fig11-14_validation_force.png",
                "fig11-14_validation_aux.png", "fig11-14_validation_accel.png", "fig11-14_validation_force_stroke.png",
                "loss_curves.png"):
        assert (out / png).stat().st_size > 10_000, png
    # quasi-static RRMS after fitting below 1 % for every damper (Table 5 rows)
    rows = [line for line in report.splitlines() if line.startswith("| 1 |") or line.startswith("| 2 |") or
            line.startswith("| 3 |") or line.startswith("| 4 |")]
    qs = [float(line.split("|")[2].split()[0]) for line in rows if "(" in line.split("|")[2]]
    assert len(qs) == 4 and max(qs) < 1.0


def test_drop_rrms_at_the_noise_floor(fitted):
    """The drop stage's optimum (the reported coefficient and gain times their calibration factors, as
    params.toml records them) fits the local damper model no worse than the true parameters through the
    same pipeline (filtered noisy strokes in, noisy force out): the floor set by the data, not by the fit.
    The reported, calibrated values are off that optimum by the local model's own bias."""
    import tomllib

    from lsdjax.fit import local_curves

    out, _ = fitted
    ds = L.data.remove_offsets(load_dataset(BUNDLED), L.data.free_fall_offsets(load_dataset(BUNDLED), 9.81))
    base = L.load_parameter_set(ROOT / "configs" / "paper.toml").parameters("mean")
    truth = load_truth(BUNDLED)["parameters"]["damper"]
    fit = L.load_parameter_set(out / "params.toml")
    doc = tomllib.loads((out / "params.toml").read_text())["lsdjax"]
    cal = doc["fit"]["calibration"]
    gains = {r["leg"]: r["value"] for r in doc["nuisances"]["gains"]}
    true_sets = {d: truth[str(d)] for d in range(1, 5)}
    opt_sets = {d: {n: float(getattr(fit.dampers[d], n)) for n in L.IDENTIFIED} for d in range(1, 5)}
    for d in opt_sets:
        opt_sets[d]["discharge_coefficient"] *= cal[f"damper_{d}"]["cd_factor"]
        assert cal[f"damper_{d}"]["cd_factor"] != 1.0
    floor = local_curves(ds, [1, 2, 3, 4], base, true_sets)
    got = local_curves(ds, [1, 2, 3, 4], base, opt_sets)
    for key in floor:
        t, meas, model_true = floor[key]
        _, _, model_opt = got[key]
        g_opt = gains[key[0]] * cal[f"damper_{key[0]}"]["gain_factor"]
        r_true, r_fit = rrms(model_true, meas), rrms(g_opt * model_opt, meas)
        assert r_fit <= r_true * 1.0001 + 1e-6, (key, r_fit, r_true)


def test_params_toml_drives_simulate(fitted, tmp_path):
    out, _ = fitted
    r = subprocess.run([sys.executable, "-m", "lsdjax.simulate", "--out", str(tmp_path / "sim"), "--config", str(out / "params.toml"),
                        "--conditions", "1", "--damper", "2"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    assert load_dataset(tmp_path / "sim").drops()[0].dampers == (2,)


def test_resume_after_kill_gives_the_same_result(fitted, tmp_path):
    out_ref, _ = fitted
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "lsdjax.fit", "--dampers", "all", "--out", str(out)], cwd=ROOT, env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    while not (out / ".checkpoints" / "drop_lm.npz").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "params.toml").exists()  # an interrupted run leaves no params.toml
    assert (out / ".checkpoints" / "qs.pkl").exists()
    r = run_fit("--dampers", "all", "--out", out, "--resume")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "loaded from checkpoint" in r.stderr
    a, b = L.load_parameter_set(out / "params.toml"), L.load_parameter_set(out_ref / "params.toml")
    for d in range(1, 5):
        for n in L.IDENTIFIED:
            assert float(getattr(a.dampers[d], n)) == pytest.approx(float(getattr(b.dampers[d], n)), rel=1e-6), (d, n)


def test_joint_refit_lowers_the_combined_cost(fitted, tmp_path):
    """``joint=True`` refits all 8 parameters of a damper on its quasi-static test and every drop at once, from
    the two stages' results (here the shared fit's saved stages, loaded as ``resume`` loads them): the combined
    RRMS falls below the two stages' and the joint stage is checkpointed."""
    out, _ = fitted
    ck = tmp_path / "ck"
    ck.mkdir()
    for name in ("qs.pkl", "drop.pkl", "calibration.pkl"):
        shutil.copy(out / ".checkpoints" / name, ck / name)
    ident = L.identify(BUNDLED, dampers=[1], joint=True, joint_iterations=3, stages=["qs", "drop"], progress=False,
                       checkpoint_dir=ck, resume=True)
    line = [x for x in ident.notes if "joint refit of all 8 parameters" in x][0]
    after, before = (float(v.split("%")[0]) for v in line.split("combined RRMS ")[1].split("(from "))
    assert after < before
    assert ident.sets[1]["stick_damping_N_s_m"] > 0 and (ck / "joint.pkl").exists()
    assert ident.rrms[1]["joint"] == pytest.approx(after / 100, rel=1e-3)


def test_python_api_matches_the_command_line(fitted, tmp_path):
    """``lsdjax.identify`` is what the command line runs: the same quasi-static stage on the same dampers gives
    the command line's parameters (the same compiled problem on the same data), and ``.save`` writes a
    loadable set."""
    out, _ = fitted
    ident = L.identify(BUNDLED, dampers="all", stages=["qs"], progress=False)
    cli = L.load_parameter_set(out / "params.toml")
    for d in ident.dampers:
        for n in L.fit.QS_NAMES:
            assert ident.sets[d][n] == pytest.approx(float(getattr(cli.dampers[d], n)), rel=1e-9), (d, n)
            assert ident.std_errors[d][n] > 0
    assert ident.validation == {} and "qs" in ident.stages and "drop" not in ident.stages
    files = ident.save(tmp_path / "api")
    assert [f.name for f in files[:2]] == ["params.toml", "report.md"] and all(f.exists() for f in files)
    saved = L.load_parameter_set(files[0])
    assert float(saved.dampers[1].air_content) == pytest.approx(ident.sets[1]["air_content"], rel=1e-12)


def test_params_toml_carries_each_dampers_correlation(fitted):
    """``[lsdjax.correlation.damper_N]``: the quasi-static stage's correlation of each damper's seven
    parameters, symmetric with a unit diagonal, read back by the diagnosis (``--baseline``); the
    compressibility parameters, fitted to one pressure-volume curve, are strongly correlated."""
    import numpy as np

    from lsdjax.diagnose._api import baseline_correlations_of

    out, _ = fitted
    corr = baseline_correlations_of(out / "params.toml")
    assert sorted(corr) == [1, 2, 3, 4]
    for d, c in corr.items():
        m = np.asarray(c["matrix"])
        assert c["names"] == list(L.fit.QS_NAMES) and m.shape == (7, 7)
        np.testing.assert_allclose(m, m.T, atol=1e-12)
        np.testing.assert_allclose(np.diag(m), 1.0, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(m) > -1e-9)  # a correlation matrix: positive semi-definite
        i, j = c["names"].index("air_content"), c["names"].index("liquid_bulk_modulus_Pa")
        assert abs(m[i, j]) > 0.3, (d, m[i, j])


def test_gains_are_reported_and_none_is_significant_on_a_calibrated_campaign(fitted):
    """The bundled campaign's force transducers are calibrated: each leg's main-force gain, profiled out of the
    drop stage and corrected for the local model's bias, is within three standard errors of 1 (params.toml
    ``[lsdjax.nuisances]`` gains, report.md's table and notes)."""
    import tomllib

    out, _ = fitted
    doc = tomllib.loads((out / "params.toml").read_text())["lsdjax"]
    rows = doc["nuisances"]["gains"]
    assert sorted(r["leg"] for r in rows) == [1, 2, 3, 4] and all(r["channel"] == "main_force_N" for r in rows)
    for r in rows:
        assert 0 < r["std_error"] < 0.01 and abs(r["value"] - 1) < 3 * r["std_error"], r
        assert r["tests"] == ["drop-c1", "drop-c2"]
    report = (out / "report.md").read_text()
    assert "## Main-force transducer gains (nuisances, not physics)" in report and "local-model bias" in report
    assert "none differs from 1 by more than three standard errors" in report


def test_offsets_are_reported_and_none_is_significant_on_a_zeroed_campaign(fitted):
    out, _ = fitted
    report = (out / "report.md").read_text()
    assert "## Transducer zero offsets (nuisances, not physics)" in report
    import tomllib

    rows = tomllib.loads((out / "params.toml").read_text())["lsdjax"]["nuisances"]["offsets"]
    assert len(rows) == 2 * (3 * 4 + 1)  # two drops x (stroke, main, aux of four legs + the body acceleration)
    # the bundled campaign was recorded zeroed: at most a chance excursion beyond 3 SE among 26 series
    assert sum(abs(r["value"]) > 3 * r["std_error"] for r in rows) <= 2
    L.load_parameter_set(out / "params.toml")  # the table does not break the loader
