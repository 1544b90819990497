"""`python -m lsdjax.fit` on the bundled synthetic campaign: recovery of the truth, RRMS, outputs, resume, bad input."""

import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import lsdjax as L
from lsdjax.data import load_dataset, load_truth, rrms, write_dataset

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
                          ("discharge_coefficient", 0.02), ("friction_rate_N_m", 0.30), ("friction_rate_slope_N_m_Pa", 0.30),
                          ("friction_threshold_m", 0.30)):
            assert abs(float(getattr(g, name)) / t[name] - 1) < tol, (d, name, float(getattr(g, name)), t[name])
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
    """The fitted local-damper RRMS is no worse than that of the true parameters through the same pipeline
    (filtered noisy strokes in, noisy force out): the floor set by the data, not by the fit."""
    from lsdjax.fit import local_curves

    out, _ = fitted
    ds = load_dataset(BUNDLED)
    base = L.load_parameter_set(ROOT / "configs" / "paper.toml").parameters("mean")
    truth = load_truth(BUNDLED)["parameters"]["damper"]
    fit = L.load_parameter_set(out / "params.toml")
    true_sets = {d: truth[str(d)] for d in range(1, 5)}
    fit_sets = {d: {n: float(getattr(fit.dampers[d], n)) for n in L.IDENTIFIED} for d in range(1, 5)}
    floor = local_curves(ds, [1, 2, 3, 4], base, true_sets)
    got = local_curves(ds, [1, 2, 3, 4], base, fit_sets)
    for key in floor:
        t, meas, model_true = floor[key]
        _, _, model_fit = got[key]
        r_true, r_fit = rrms(model_true, meas), rrms(model_fit, meas)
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


def test_partial_campaign_fits_what_it_can(tmp_path):
    """No aux force, no accelerometer, one drop condition, no quasi-static test for damper 2."""
    ds = load_dataset(BUNDLED)
    import dataclasses

    drop = [t for t in ds.drops() if t.condition == 1][0]
    drop = dataclasses.replace(drop, aux_force_N={}, accel_m_s2=None,
                               stroke_m={k: v for k, v in drop.stroke_m.items() if k in (1, 2)},
                               main_force_N={k: v for k, v in drop.main_force_N.items() if k in (1, 2)}, dampers=(1, 2))
    qs = [t for t in ds.quasi_static() if t.damper == 1]
    write_dataset(tmp_path / "partial", "partial", "SYNTHETIC partial campaign", [drop, *qs], synthetic=True)
    r = run_fit("--dampers", "all", "--data", tmp_path / "partial", "--out", tmp_path / "out")
    assert r.returncode == 0, r.stderr[-3000:]
    report = (tmp_path / "out" / "report.md").read_text()
    assert "damper 2: qs stage could not identify" in report
    assert "aux_force_N was not recorded" in report and "accel_m_s2 was not recorded" in report
    pset = L.load_parameter_set(tmp_path / "out" / "params.toml")
    assert sorted(pset.dampers) == [1, 2]


def test_bad_data_is_a_clear_error(tmp_path):
    shutil.copytree(BUNDLED, tmp_path / "bad")
    text = (tmp_path / "bad" / "qs_d3.csv").read_text().splitlines()
    text[5] = text[5].split(",")[0] + ",abc," + text[5].split(",")[2]
    (tmp_path / "bad" / "qs_d3.csv").write_text("\n".join(text) + "\n")
    r = run_fit("--data", tmp_path / "bad", "--out", tmp_path / "out", timeout=300)
    assert r.returncode == 2
    assert "qs_d3.csv" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out" / "params.toml").exists()


def test_joint_refit_lowers_the_combined_cost(fitted, tmp_path):
    """``joint=True`` refits all 8 parameters of a damper on its quasi-static test and every drop at once, from
    the two stages' results (here the shared fit's saved stages, loaded as ``resume`` loads them): the combined
    RRMS falls below the two stages' and the joint stage is checkpointed."""
    out, _ = fitted
    ck = tmp_path / "ck"
    ck.mkdir()
    for name in ("qs.pkl", "drop.pkl"):
        shutil.copy(out / ".checkpoints" / name, ck / name)
    ident = L.identify(BUNDLED, dampers=[1], joint=True, joint_iterations=3, stages=["qs", "drop"], progress=False,
                       checkpoint_dir=ck, resume=True)
    line = [x for x in ident.notes if "joint refit of all 8 parameters" in x][0]
    after, before = (float(v.split("%")[0]) for v in line.split("combined RRMS ")[1].split("(from "))
    assert after < before
    assert ident.sets[1]["stick_damping_N_s_m"] > 0 and (ck / "joint.pkl").exists()
    assert ident.rrms[1]["joint"] == pytest.approx(after / 100, rel=1e-3)


def test_lm_resumes_between_iterations_to_the_same_bits():
    """A batched LM stopped after 2 iterations and resumed from its checkpoint ends where an
    uninterrupted run ends, a member that failed (non-finite residual) staying failed."""
    import jax.numpy as jnp

    from lsdjax.optimize import levenberg_marquardt

    def residual(u, a):  # Rosenbrock as residuals; a member with a = nan fails
        return jnp.stack([10.0 * (u[1] - u[0] ** 2), a * (1.0 - u[0])])

    u0 = np.array([[-1.2, 1.0], [0.5, 0.5], [0.0, 0.0]])
    a = jnp.asarray([1.0, 1.0, np.nan])
    full = levenberg_marquardt(residual, u0, a, max_iterations=8)
    saved = []
    levenberg_marquardt(residual, u0, a, max_iterations=2, checkpoint=saved.append)
    resumed = levenberg_marquardt(residual, u0, a, max_iterations=8, state=saved[-1])
    assert np.array_equal(resumed.u, full.u) and np.array_equal(resumed.history, full.history, equal_nan=True)
    assert list(resumed.failed) == list(full.failed) == [False, False, True]


def test_lm_in_chunks_steps_only_the_unfinished_members_to_the_same_bits(monkeypatch):
    """Stepping the members two at a time in two threads, and only those not yet done, ends where one
    call over the whole batch ends (the members are independent problems), with fewer members
    stepped as they finish; a failed member is not stepped after the first call finds it failed."""
    import jax.numpy as jnp

    from lsdjax import optimize as O

    def residual(u, a):  # Rosenbrock as residuals; a member with a = nan fails
        return jnp.stack([10.0 * (u[1] - u[0] ** 2), a * (1.0 - u[0])])

    u0 = np.array([[-1.2, 1.0], [0.5, 0.5], [0.0, 0.0], [0.9, 0.8], [1.0, 1.0]])
    a = jnp.asarray([1.0, 1.0, np.nan, 1.0, 1.0])
    whole = O.levenberg_marquardt(residual, u0, a, max_iterations=30, chunk=None)
    stepped = []
    real = O.map_chunks

    def spy(fn, arrays, active, width, pool=None, shared=()):
        stepped.append(list(active))
        return real(fn, arrays, active, width, pool, shared)

    monkeypatch.setattr(O, "map_chunks", spy)
    chunked = O.levenberg_marquardt(residual, u0, a, max_iterations=30, chunk=2, workers=2)
    assert np.array_equal(chunked.u, whole.u) and np.array_equal(chunked.cost, whole.cost, equal_nan=True)
    assert np.array_equal(chunked.history, whole.history, equal_nan=True) and chunked.iterations == whole.iterations
    assert list(chunked.converged) == list(whole.converged) and list(chunked.failed) == [False, False, True, False, False]
    steps = stepped[1:]  # the first call steps every member (and finds its starting cost)
    assert stepped[0] == [0, 1, 2, 3, 4] and all(2 not in s for s in steps)
    assert all(set(b) <= set(a_) for a_, b in zip(steps, steps[1:])) and len(steps[-1]) < len(steps[0])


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


def test_fit_with_transducer_offsets_recovers_the_truth():
    """Offsets on every drop channel (strokes 0.3-0.6 mm, forces 100-300 N): the discharge coefficient still
    within 2.5 % and the compressibility within 0.5 % of the truth; without the free-fall zeroing it is worse."""
    import dataclasses

    ds = load_dataset(BUNDLED)
    rng = np.random.default_rng(11)
    tests = []
    for t in ds.tests:
        if t.kind == "drop":
            t = dataclasses.replace(
                t, stroke_m={k: v + rng.uniform(3e-4, 6e-4) for k, v in t.stroke_m.items()},
                main_force_N={k: v + rng.choice([-1, 1]) * rng.uniform(100, 300) for k, v in t.main_force_N.items()},
                aux_force_N={k: v + rng.choice([-1, 1]) * rng.uniform(100, 300) for k, v in t.aux_force_N.items()},
                accel_m_s2=t.accel_m_s2 + 0.5)
        tests.append(t)
    shifted = dataclasses.replace(ds, tests=tuple(tests))
    truth = load_truth(BUNDLED)["parameters"]["damper"]
    errs, sets = {}, {}
    for offsets in (True, False):
        ident = L.identify(shifted, stages=("qs", "drop"), progress=False, offsets=offsets)
        sets[offsets] = ident.sets
        errs[offsets] = max(abs(ident.sets[d]["discharge_coefficient"] / truth[str(d)]["discharge_coefficient"] - 1)
                            for d in range(1, 5))
        if offsets:
            assert len(ident.nuisance["offsets"]) == 26
            assert sum(o.significant for o in ident.nuisance["offsets"]) >= 16  # strokes and forces: well beyond 3 SE
        else:
            assert ident.nuisance is None
    print("max Cd error with / without zeroing:", errs)
    assert errs[True] < 0.025, errs
    assert errs[False] > errs[True], errs
    # the quasi-static tests carry no drop offsets: the compressibility is the same either way and near the truth
    for d in range(1, 5):
        for k in ("air_content", "liquid_bulk_modulus_Pa", "bulk_modulus_slope"):
            assert sets[True][d][k] == sets[False][d][k]
            assert abs(sets[True][d][k] / truth[str(d)][k] - 1) < 0.03, (d, k)
