"""Dispersion sweeps: the Python API (``lsdjax.sweep(...)`` -> Sweep), option checks, statistics,
sensitivities, devices, processes, resume, failures, and ``python -m lsdjax.sweep``.

The fast tier checks the options (no simulation), the block plan, the statistics and one tiny
sweep through the API; the command-line runs, devices and processes are ``slow``.
"""

import inspect
import json
import os
import subprocess
import sys
import tomllib
import types

import numpy as np
import pytest

import lsdjax
from lsdjax import sweep
from lsdjax.errors import ParameterError
from lsdjax.sweep.__main__ import main
from lsdjax.sweep._execution import finish_batches, open_batches
from lsdjax.sweep._program import _simulate_batch

from conftest import ROOT

ENV = dict(os.environ, LSDJAX_JAX_CACHE=str(ROOT / ".jax_cache"))
ARGS = ["--n", "24", "--batch", "8", "--velocity", "0.8:2.5", "--limit", "force_N=6000", "--seed", "3"]
API = dict(velocity=(0.8, 2.5), limits={"force_N": 6000.0}, seed=3, batch=4, progress=False)  # 8 samples in 2 blocks of 4


def run_sweep(out, *extra, env=ENV):
    r = subprocess.run([sys.executable, "-m", "lsdjax.sweep", *ARGS, "--out", str(out), *extra], capture_output=True, text=True,
                       cwd=ROOT, timeout=900, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


@pytest.fixture(scope="module")
def one_device(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "one"
    run_sweep(out)
    return out


@pytest.fixture(scope="module")
def tiny_run(paper_set, tmp_path_factory):
    """8 samples through the Python API, run in an empty working folder: ``(Sweep, that folder)``."""
    cwd, back = tmp_path_factory.mktemp("cwd"), os.getcwd()
    os.chdir(cwd)
    try:
        return lsdjax.sweep(paper_set, 8, **API), cwd
    finally:
        os.chdir(back)


@pytest.fixture(scope="module")
def tiny(tiny_run):
    return tiny_run[0]


# ----------------------------------------------------------------------------- the Python API (fast)


def test_the_package_is_callable_as_its_sweep_function(paper_set):
    import lsdjax.sweep as s

    assert isinstance(lsdjax.sweep, types.ModuleType) and lsdjax.sweep is s and callable(lsdjax.sweep)
    assert inspect.isfunction(lsdjax.sweep.sweep) and isinstance(lsdjax.sweep.Sweep, type)
    assert list(inspect.signature(s).parameters)[:2] == ["params", "n"] and s.__call__.__doc__ == s.sweep.__doc__
    with pytest.raises(ParameterError, match=r"^n=0: must be at least 2"):
        s(paper_set, 0)  # the call reaches sweep() and its checks


def test_api_sweep_summary_samples_and_sensitivities(tiny_run):
    tiny, cwd = tiny_run
    assert list(cwd.iterdir()) == []  # no output folder unless asked
    assert tiny.n == 8 and tiny.failed == [] and tiny.samples["ok"].all()
    x = tiny.samples["peak_main_force_N"]
    s = tiny.summary["peak_main_force_N"]
    assert s["mean"] == pytest.approx(float(np.mean(x)), rel=1e-12) and s["q01"] <= s["q50"] <= s["q99"]
    assert s["exceedance"] == {6000.0: float(np.mean(x > 6000.0))}
    assert tiny.summary["max_stroke_m"]["exceedance"] == {}
    assert set(tiny.samples) == {*sweep.INPUTS, *sweep.OUTPUTS, "ok"}
    assert np.all((tiny.samples["velocity_m_s"] >= 0.8) & (tiny.samples["velocity_m_s"] <= 2.5))
    assert np.all(tiny.samples["upper_mass_kg"] == 44.5)
    assert set(tiny.sensitivities) == set(sweep.CONTINUOUS) and set(tiny.sensitivities["max_stroke_m"]) == set(sweep.INPUTS)
    assert tiny.sensitivities["peak_main_force_N"]["velocity_m_s"] > 0.5  # faster landings, larger peak force
    env = tiny.envelope
    assert env["main_force_N"].shape == env["stroke_m"].shape == (8, len(env["t_s"]))
    assert np.max(env["stroke_m"], axis=1) == pytest.approx(tiny.samples["max_stroke_m"], rel=0.05)  # the 500 Hz history holds the peak
    assert "n=8" in repr(tiny) and len(repr(tiny)) < 400


def test_api_save_writes_what_the_command_line_writes(tiny, tmp_path):
    paths = tiny.save(tmp_path / "saved")
    assert {p.name for p in paths} == {"summary.toml", "samples.npz", "histograms.png", "envelopes.png", "sensitivity.png"}
    summary = tomllib.loads((tmp_path / "saved" / "summary.toml").read_text())
    assert summary["format"] == "lsd-sweep/1" and summary["n"] == 8 and summary["failed"] == 0
    assert summary["statistics"]["max_stroke_m"] == {k: v for k, v in tiny.summary["max_stroke_m"].items() if k != "exceedance"}
    assert summary["exceedance"]["force_N"]["count"] == int(np.sum(tiny.samples["peak_main_force_N"] > 6000))
    assert summary["sensitivity_dlog_dlog"] == tiny.sensitivities
    data = np.load(tmp_path / "saved" / "samples.npz")
    assert np.array_equal(data["outputs"], tiny.outputs()) and list(data["output_names"]) == list(sweep.OUTPUTS)
    assert np.array_equal(data["damper_air_content"], tiny.samples["air_content"])


def test_api_checkpoints_only_where_asked_and_resumes_the_same_bits(tiny, paper_set, tmp_path):
    out = tmp_path / "ck"
    first = lsdjax.sweep(paper_set, 8, **API, out_dir=out)
    assert sorted(p.name for p in out.iterdir()) == [".batches"]  # block files only; .save() writes the rest
    assert len(list((out / ".batches").glob("block_*.npz"))) == 2
    assert np.array_equal(first.outputs(), tiny.outputs())
    assert json.loads((out / ".batches" / "meta.json").read_text())["done"] is True
    mtimes = {p: p.stat().st_mtime_ns for p in (out / ".batches").glob("block_*.npz")}
    again = lsdjax.sweep(paper_set, 8, **API, out_dir=out, resume=True)
    assert np.array_equal(again.outputs(), tiny.outputs())
    assert {p: p.stat().st_mtime_ns for p in (out / ".batches").glob("block_*.npz")} == mtimes  # read, not recomputed


# ----------------------------------------------------------------------------- option checks (fast, nothing simulated)


@pytest.mark.parametrize("kwargs, message", [
    ({"batch": 0}, "batch=0: must be at least 1"),
    ({"n": 0}, "n=0: must be at least 2"),
    ({"n": 10.0}, "n=10.0: must be an integer"),
    ({"velocity": (3.0, 1.0)}, "velocity=(3.0, 1.0): need 0 < lo <= hi"),
    ({"velocity": ()}, "velocity=(): expected a pair (lo, hi)"),
    ({"mass": (float("nan"), 40.0)}, "mass=(nan, 40.0): expected two finite numbers"),
    ({"height": (0.1, 0.2), "velocity": (1.0, 2.0)}, "height=(0.1, 0.2): give a velocity range or a height range, not both"),
    ({"limits": {"forc_N": 1.0}}, "unknown output 'forc_N' (did you mean 'force_N'?)"),
    ({"limits": {"cavitation": 0.5}}, "unknown output 'cavitation'"),
    ({"rtol": -1e-5}, "rtol=-1e-05: must lie in [1e-10, 0.001]"),
    ({"seed": -1}, "seed=-1: must be at least 0"),
    ({"dispersion": "uniform"}, "dispersion='uniform': choose one of covariance, std_error"),
    ({"resume": True, "fresh": True}, "fresh=True: cannot be combined with resume=True"),
    ({"process_index": 1, "process_count": 2, "out_dir": None}, "process_count=2: several processes share their blocks through an out_dir"),
    ({"params": "nowhere.toml"}, "params='nowhere.toml': parameter file not found"),
])
def test_bad_options_are_named_before_any_folder_is_touched(paper_set, tmp_path, kwargs, message):
    out = tmp_path / "never"
    kwargs = {"params": paper_set, "n": 8, "out_dir": out, "progress": False, **kwargs}
    with pytest.raises(ParameterError) as err:
        lsdjax.sweep(kwargs.pop("params"), kwargs.pop("n"), **kwargs)
    assert message in str(err.value)
    assert not out.exists()


def _other_run(out, n_blocks=2):
    """A .batches folder as another sweep (other options) leaves it."""
    bdir = out / ".batches"
    bdir.mkdir(parents=True)
    (bdir / "meta.json").write_text(json.dumps({"layout": 2, "fingerprint": "0" * 64, "options": {"n": 48, "seed": 9}}))
    for k in range(n_blocks):
        np.savez(bdir / f"block_{k:06d}_8.npz", outputs=np.zeros((8, 7)))
    return sorted(bdir.iterdir())


def test_another_runs_blocks_are_refused_not_deleted(paper_set, tmp_path):
    kept = _other_run(tmp_path)
    with pytest.raises(ParameterError, match=r"holds 2 finished block\(s\) of an unfinished sweep with other options "
                                             r"\(n 48 \(now 8\), seed 9 \(now 0\)\).*pass fresh=True to discard them"):
        lsdjax.sweep(paper_set, 8, out_dir=tmp_path, progress=False)
    with pytest.raises(ParameterError, match=r"of a sweep with other options .*pass fresh=True instead of resume=True"):
        lsdjax.sweep(paper_set, 8, out_dir=tmp_path, resume=True, progress=False)
    assert sorted((tmp_path / ".batches").iterdir()) == kept


def test_the_command_line_names_its_flags_and_keeps_the_blocks(tmp_path, monkeypatch, capsys):
    from conftest import _CACHE

    monkeypatch.setenv("LSDJAX_JAX_CACHE", _CACHE)
    kept = _other_run(tmp_path)
    assert main(["--batch", "0", "--out", str(tmp_path)]) == 2
    assert main(["--n", "8", "--out", str(tmp_path)]) == 2
    assert main(["--limit", "forc_N=6000", "--out", str(tmp_path)]) == 2
    assert main(["--resume", "--fresh", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "lsdjax.sweep: error: --batch 0: must be at least 1" in err and "Traceback" not in err
    assert "error: --out " in err and "pass --fresh to discard them" in err and "fresh=True" not in err
    assert "--limit forc_N=6000: unknown output 'forc_N'" in err
    assert "--fresh: cannot be combined with --resume" in err
    assert sorted((tmp_path / ".batches").iterdir()) == kept


def test_open_batches_discards_only_what_it_says(tmp_path):
    """Another run's unfinished blocks go only with fresh; an identical run's are resumed, refused
    without resume while unfinished, and replaced once finished; every discard is said."""
    said = []
    options, digest = {"n": 8, "seed": 0}, "f" * 64
    _other_run(tmp_path)
    bdir = open_batches(tmp_path, options, digest, resume=False, fresh=True, message=said.append)
    assert "discarding 2 finished block(s) of an unfinished sweep" in said[-1] and list(bdir.glob("block_*")) == []
    open_batches(tmp_path, options, digest, resume=True, fresh=False, message=said.append)
    assert "no finished blocks" in said[-1]
    np.savez(bdir / "block_000000_8.npz", outputs=np.zeros((8, 7)))
    open_batches(tmp_path, options, digest, resume=True, fresh=False, message=said.append)  # identical run, resumed: kept
    assert "resuming: 1 finished block(s)" in said[-1] and len(list(bdir.glob("block_*"))) == 1
    with pytest.raises(ParameterError, match="an unfinished sweep with these options; pass resume=True to continue it"):
        open_batches(tmp_path, options, digest, resume=False, fresh=False, message=said.append)
    assert len(list(bdir.glob("block_*"))) == 1
    finish_batches(bdir)
    open_batches(tmp_path, {"n": 9}, "e" * 64, resume=False, fresh=False, message=said.append)  # finished: replaced, said
    assert "replacing the 1 block(s) of the finished sweep" in said[-1] and list(bdir.glob("block_*")) == []
    meta = json.loads((bdir / "meta.json").read_text())
    assert meta["options"] == {"n": 9} and meta["done"] is False


def test_bad_arguments_are_clear():
    r = subprocess.run([sys.executable, "-m", "lsdjax.sweep", "--velocity", "3:1", "--out", "/tmp/never"], capture_output=True,
                       text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and "--velocity 3:1: need 0 < lo <= hi" in r.stderr and "Traceback" not in r.stderr


# ----------------------------------------------------------------------------- sampling, blocks, statistics (fast)


def test_block_plan_covers_every_sample_once_in_even_blocks():
    v = np.random.default_rng(0).uniform(0.5, 3.0, 1000)
    width, blocks = sweep.plan_blocks(v, 256)
    assert width == 250 and [len(b) for b in blocks] == [250] * 4  # 4 blocks of 250, no padding (not 4 x 256)
    assert np.array_equal(np.sort(np.concatenate(blocks)), np.arange(1000))
    assert all(np.all(np.diff(v[b]) >= 0) for b in blocks) and v[blocks[0]].max() <= v[blocks[1]].min()
    width, blocks = sweep.plan_blocks(v[:7], 256)
    assert width == 7 and len(blocks) == 1


def test_drop_height_range_gives_free_fall_velocities(paper_set):
    s = sweep.draw_samples(paper_set, 2000, 0, None, (44.5, 44.5), height=(0.02, 0.3))
    h = s.velocity_m_s**2 / (2 * float(paper_set.parameters("mean").vehicle.gravity_m_s2))
    assert h.min() >= 0.02 and h.max() <= 0.3
    assert abs(np.mean(h) - 0.16) < 0.01  # uniform in height, not in velocity (that would give a mean height of 0.13)


def test_failed_samples_are_counted_not_averaged():
    outputs = np.array([[1.0] * 7, [np.nan] * 7, [3.0] * 7])
    ok = np.array([True, False, True])
    stats, exceed = sweep.statistics(outputs, ok, {"force_N": 2.0})
    assert stats["peak_main_force_N"]["mean"] == 2.0
    assert exceed["force_N"]["count"] == 1 and exceed["force_N"]["probability"] == 0.5


# ----------------------------------------------------------------------------- command line, devices, processes (slow)


@pytest.mark.slow
def test_summary_matches_samples(one_device):
    summary = tomllib.loads((one_device / "summary.toml").read_text())
    data = np.load(one_device / "samples.npz")
    assert summary["n"] == 24 and summary["failed"] == 0 and data["ok"].all()
    j = list(data["output_names"]).index("peak_main_force_N")
    x = data["outputs"][:, j]
    assert summary["statistics"]["peak_main_force_N"]["mean"] == pytest.approx(float(np.mean(x)), rel=1e-12)
    assert summary["exceedance"]["force_N"]["count"] == int(np.sum(x > 6000))
    assert np.all(data["velocity_m_s"] >= 0.8) and np.all(data["velocity_m_s"] <= 2.5)
    for png in ("histograms.png", "envelopes.png", "sensitivity.png"):
        assert (one_device / png).stat().st_size > 5000


@pytest.mark.slow
def test_api_and_command_line_give_the_same_sweep(one_device, paper_set):
    sw = lsdjax.sweep(ROOT / "configs" / "paper.toml", 24, velocity=(0.8, 2.5), limits={"force_N": 6000}, seed=3, batch=8, progress=False)
    assert np.array_equal(sw.outputs(), np.load(one_device / "samples.npz")["outputs"])  # to the last bit
    summary = tomllib.loads((one_device / "summary.toml").read_text())
    assert summary["sensitivity_dlog_dlog"] == sw.sensitivities and summary["regression_dlog_dlog"] == sw.regression


@pytest.mark.slow
def test_sensitivities_agree_with_the_samples(one_device):
    """Autodiff sensitivities at the mean and regression on the samples agree in sign for the main drivers.

    (They are different quantities: the local elasticity at the middle velocity, 1.28, and the
    average slope over 0.8-2.5 m/s from 24 samples, 0.94; the force grows faster than a power law.)
    """
    summary = tomllib.loads((one_device / "summary.toml").read_text())
    sens, reg = summary["sensitivity_dlog_dlog"]["peak_main_force_N"], summary["regression_dlog_dlog"]["peak_main_force_N"]
    assert sens["velocity_m_s"] > 0.5 and reg["velocity_m_s"] > 0.5
    assert sens["discharge_coefficient"] < 0


@pytest.mark.slow
def test_sensitivity_matches_finite_differences(paper_set):
    """d log(peak main force) / d log(velocity) and / d log(Cd) by autodiff against central differences."""
    import jax.numpy as jnp

    from lsdjax.systems import Landing

    base = paper_set.parameters("mean")
    sens = sweep.sensitivities(base, 1.65, 44.5)["peak_main_force_N"]
    cd = float(base.damper.discharge_coefficient)

    def peak(v=1.65, c=cd):
        d = {k: jnp.asarray([float(getattr(base.damper, k))]) for k in sweep.SPREAD_PARAMS}
        d["discharge_coefficient"] = jnp.asarray([c])
        return float(_simulate_batch(Landing(), base, d, jnp.asarray([v]), jnp.asarray([44.5]))[0][0, 0])

    h = 1e-3
    fd_v = (np.log(peak(v=1.65 * (1 + h))) - np.log(peak(v=1.65 * (1 - h)))) / (np.log1p(h) - np.log1p(-h))
    fd_c = (np.log(peak(c=cd * (1 + h))) - np.log(peak(c=cd * (1 - h)))) / (np.log1p(h) - np.log1p(-h))
    assert sens["velocity_m_s"] == pytest.approx(fd_v, rel=0.02)
    assert sens["discharge_coefficient"] == pytest.approx(fd_c, rel=0.02)


@pytest.mark.slow
def test_two_devices_give_identical_results(one_device, tmp_path):
    env = dict(ENV, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    r = run_sweep(tmp_path / "two", env=env)
    assert "on 2 device(s)" in r.stdout
    a, b = np.load(one_device / "samples.npz"), np.load(tmp_path / "two" / "samples.npz")
    assert np.array_equal(a["outputs"], b["outputs"])  # to the last bit
    sa = tomllib.loads((one_device / "summary.toml").read_text())["statistics"]
    sb = tomllib.loads((tmp_path / "two" / "summary.toml").read_text())["statistics"]
    assert sa == sb


@pytest.mark.slow
def test_resume_reuses_finished_batches(one_device, tmp_path):
    import shutil

    out = tmp_path / "resumed"
    shutil.copytree(one_device, out)
    batches = sorted((out / ".batches").glob("block_*.npz"))
    assert len(batches) == 3  # 24 samples in blocks of 8
    batches[1].unlink()
    kept = {p.name: p.stat().st_mtime_ns for p in (batches[0], batches[2])}
    r = run_sweep(out, "--resume")
    assert "resuming: 2 finished block(s)" in r.stderr
    assert {p.name: p.stat().st_mtime_ns for p in (batches[0], batches[2])} == kept
    assert np.array_equal(np.load(out / "samples.npz")["outputs"], np.load(one_device / "samples.npz")["outputs"])


@pytest.mark.slow
def test_processes_share_the_blocks_and_merge(one_device, tmp_path, monkeypatch):
    """Two processes on one --out (as on two hosts): process 1 leaves its blocks, process 0 merges; same bits."""
    from conftest import _CACHE

    monkeypatch.setenv("LSDJAX_JAX_CACHE", _CACHE)
    out = tmp_path / "procs"
    assert main([*ARGS, "--out", str(out), "--process-index", "1", "--process-count", "2"]) == 0
    assert not (out / "summary.toml").exists()
    assert [p.name for p in sorted((out / ".batches").glob("block_*.npz"))] == ["block_000001_8.npz"]
    assert main([*ARGS, "--out", str(out), "--process-index", "0", "--process-count", "2", "--wait-s", "0"]) == 0
    assert np.array_equal(np.load(out / "samples.npz")["outputs"], np.load(one_device / "samples.npz")["outputs"])


@pytest.mark.slow
def test_block_files_keep_only_the_envelope_samples(one_device, paper_set, tmp_path):
    """Memory and disk stay flat in n: only the first ``envelope_samples`` time histories are kept."""
    samples = sweep.draw_samples(paper_set, 24, 3, (0.8, 2.5), (44.5, 44.5))
    outputs, ok, env, t_env, _ = sweep.run_batches(samples, paper_set.parameters("mean"), batch=8, out_dir=tmp_path, resume=False,
                                                   envelope_samples=10)
    assert env.shape == (10, 2, len(t_env)) and np.all(np.any(env != 0, axis=(1, 2)))
    kept = sum(len(np.load(p)["series"]) for p in (tmp_path / ".batches").glob("block_*.npz"))
    assert kept == 10
    assert np.array_equal(outputs, np.load(one_device / "samples.npz")["outputs"])  # same samples, same bits


@pytest.mark.slow
def test_parameter_file_effects_enter_the_sweep(one_device, paper_set, tmp_path):
    """A params.toml carrying catalogue effects (an improved model from lsdjax.diagnose) is swept with
    them: a body mode changes every landing's peak acceleration; transducer dynamics, which act
    on recordings only, are left out."""
    from lsdjax.params import load_parameter_set

    cfg = tmp_path / "improved.toml"
    cfg.write_text((ROOT / "configs" / "paper.toml").read_text()
                   + "\n[lsdjax.effects.body_flexibility]\nmass_fraction = 0.2\nfrequency_hz = 31.5\ndamping_ratio = 0.05\n"
                   + "\n[lsdjax.effects.transducer_dynamics]\nforce_lag_s = 1e-3\n")
    landing, effects, left_out = sweep.landing_of(load_parameter_set(cfg))
    assert list(effects) == ["body_flexibility"] and left_out == ("transducer_dynamics",)
    samples = sweep.draw_samples(paper_set, 24, 3, (0.8, 2.5), (44.5, 44.5))  # one_device's samples
    outputs, ok, _, _, _ = sweep.run_batches(samples, paper_set.parameters("mean"), batch=8, out_dir=None, resume=False,
                                             landing=landing)
    plain = np.load(one_device / "samples.npz")
    j = list(plain["output_names"]).index("peak_accel_m_s2")
    change = outputs[:, j] / plain["outputs"][:, j] - 1.0
    assert ok.all() and np.all(np.abs(change) > 0.01), change


@pytest.mark.slow
def test_missing_process_is_named(tmp_path, monkeypatch, capsys):
    from conftest import _CACHE

    monkeypatch.setenv("LSDJAX_JAX_CACHE", _CACHE)
    assert main([*ARGS, "--out", str(tmp_path / "alone"), "--process-index", "0", "--process-count", "3", "--wait-s", "0"]) == 2
    err = capsys.readouterr().err
    assert "never arrived" in err and "[1, 2]" in err
    assert not (tmp_path / "alone" / "summary.toml").exists()
