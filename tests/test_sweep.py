"""`python -m lsdjax.sweep`: statistics, sensitivities, devices, resume, failures."""

import os
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from lsdjax import sweep

from conftest import ROOT

ENV = dict(os.environ, LSDJAX_JAX_CACHE=str(ROOT / ".jax_cache"))
ARGS = ["--n", "24", "--batch", "8", "--velocity", "0.8:2.5", "--limit", "force_N=6000", "--seed", "3"]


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


def test_sensitivities_agree_with_the_samples(one_device):
    """Autodiff sensitivities at the mean and regression on the samples agree in sign for the main drivers.

    (They are different quantities: the local elasticity at the middle velocity, 1.28, and the
    average slope over 0.8-2.5 m/s from 24 samples, 0.94; the force grows faster than a power law.)
    """
    summary = tomllib.loads((one_device / "summary.toml").read_text())
    sens, reg = summary["sensitivity_dlog_dlog"]["peak_main_force_N"], summary["regression_dlog_dlog"]["peak_main_force_N"]
    assert sens["velocity_m_s"] > 0.5 and reg["velocity_m_s"] > 0.5
    assert sens["discharge_coefficient"] < 0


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
        return float(sweep._simulate_batch(Landing(), base, d, jnp.asarray([v]), jnp.asarray([44.5]))[0][0, 0])

    h = 1e-3
    fd_v = (np.log(peak(v=1.65 * (1 + h))) - np.log(peak(v=1.65 * (1 - h)))) / (np.log1p(h) - np.log1p(-h))
    fd_c = (np.log(peak(c=cd * (1 + h))) - np.log(peak(c=cd * (1 - h)))) / (np.log1p(h) - np.log1p(-h))
    assert sens["velocity_m_s"] == pytest.approx(fd_v, rel=0.02)
    assert sens["discharge_coefficient"] == pytest.approx(fd_c, rel=0.02)


def test_two_devices_give_identical_results(one_device, tmp_path):
    env = dict(ENV, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    r = run_sweep(tmp_path / "two", env=env)
    assert "on 2 device(s)" in r.stdout
    a, b = np.load(one_device / "samples.npz"), np.load(tmp_path / "two" / "samples.npz")
    assert np.array_equal(a["outputs"], b["outputs"])  # to the last bit
    sa = tomllib.loads((one_device / "summary.toml").read_text())["statistics"]
    sb = tomllib.loads((tmp_path / "two" / "summary.toml").read_text())["statistics"]
    assert sa == sb


def test_resume_reuses_finished_batches(one_device, tmp_path):
    import shutil

    out = tmp_path / "resumed"
    shutil.copytree(one_device, out)
    batches = sorted((out / ".batches").glob("block_*.npz"))
    assert len(batches) == 3  # 24 samples in blocks of 8
    batches[1].unlink()
    kept = {p.name: p.stat().st_mtime_ns for p in (batches[0], batches[2])}
    run_sweep(out, "--resume")
    assert {p.name: p.stat().st_mtime_ns for p in (batches[0], batches[2])} == kept
    assert np.array_equal(np.load(out / "samples.npz")["outputs"], np.load(one_device / "samples.npz")["outputs"])


def test_processes_share_the_blocks_and_merge(one_device, tmp_path, monkeypatch):
    """Two processes on one --out (as on two hosts): process 1 leaves its blocks, process 0 merges; same bits."""
    from conftest import _CACHE

    monkeypatch.setenv("LSDJAX_JAX_CACHE", _CACHE)
    out = tmp_path / "procs"
    assert sweep.main([*ARGS, "--out", str(out), "--process-index", "1", "--process-count", "2"]) == 0
    assert not (out / "summary.toml").exists()
    assert [p.name for p in sorted((out / ".batches").glob("block_*.npz"))] == ["block_000001_8.npz"]
    assert sweep.main([*ARGS, "--out", str(out), "--process-index", "0", "--process-count", "2", "--wait-s", "0"]) == 0
    assert np.array_equal(np.load(out / "samples.npz")["outputs"], np.load(one_device / "samples.npz")["outputs"])


def test_block_files_keep_only_the_envelope_samples(one_device, paper_set, tmp_path, monkeypatch):
    """Memory and disk stay flat in n: only the first ENVELOPE_SAMPLES time histories are kept."""
    monkeypatch.setattr(sweep, "ENVELOPE_SAMPLES", 10)
    samples = sweep.draw_samples(paper_set, 24, 3, (0.8, 2.5), (44.5, 44.5))
    outputs, ok, env, t_env, _ = sweep.run_batches(samples, paper_set.parameters("mean"), batch=8, out_dir=tmp_path, resume=False)
    assert env.shape == (10, 2, len(t_env)) and np.all(np.any(env != 0, axis=(1, 2)))
    kept = sum(len(np.load(p)["series"]) for p in (tmp_path / ".batches").glob("block_*.npz"))
    assert kept == 10
    assert np.array_equal(outputs, np.load(one_device / "samples.npz")["outputs"])  # same samples, same bits


def test_parameter_file_effects_enter_the_sweep(one_device, paper_set, tmp_path, capsys):
    """A params.toml carrying catalogue effects (an improved model from lsdjax.diagnose) is swept with
    them: a body mode changes every landing's peak acceleration; transducer dynamics, which act
    on recordings only, are left out with a message."""
    from lsdjax.params import load_parameter_set

    cfg = tmp_path / "improved.toml"
    cfg.write_text((ROOT / "configs" / "paper.toml").read_text()
                   + "\n[lsdjax.effects.body_flexibility]\nmass_fraction = 0.2\nfrequency_hz = 31.5\ndamping_ratio = 0.05\n"
                   + "\n[lsdjax.effects.transducer_dynamics]\nforce_lag_s = 1e-3\n")
    landing, effects = sweep._landing_of(load_parameter_set(cfg))
    assert list(effects) == ["body_flexibility"] and "transducer_dynamics" in capsys.readouterr().err
    samples = sweep.draw_samples(paper_set, 24, 3, (0.8, 2.5), (44.5, 44.5))  # one_device's samples
    outputs, ok, _, _, _ = sweep.run_batches(samples, paper_set.parameters("mean"), batch=8, out_dir=tmp_path / "s", resume=False,
                                             landing=landing)
    plain = np.load(one_device / "samples.npz")
    j = list(plain["output_names"]).index("peak_accel_m_s2")
    change = outputs[:, j] / plain["outputs"][:, j] - 1.0
    assert ok.all() and np.all(np.abs(change) > 0.01), change


def test_missing_process_is_named(tmp_path, monkeypatch, capsys):
    from conftest import _CACHE

    monkeypatch.setenv("LSDJAX_JAX_CACHE", _CACHE)
    assert sweep.main([*ARGS, "--out", str(tmp_path / "alone"), "--process-index", "0", "--process-count", "3", "--wait-s", "0"]) == 2
    err = capsys.readouterr().err
    assert "never arrived" in err and "[1, 2]" in err
    assert not (tmp_path / "alone" / "summary.toml").exists()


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


def test_bad_arguments_are_clear():
    r = subprocess.run([sys.executable, "-m", "lsdjax.sweep", "--velocity", "3:1", "--out", "/tmp/never"], capture_output=True,
                       text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and "--velocity" in r.stderr and "Traceback" not in r.stderr
