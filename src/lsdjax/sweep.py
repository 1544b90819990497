"""Dispersion sweeps: ``python -m lsdjax.sweep``.

Samples damper parameters from a fitted dispersion and landing conditions from ranges,
simulates every sample with the full 3-DOF model in vmapped batches laid across all JAX
devices, and reports the spread of the landing loads.

* Damper parameters: ``--dispersion covariance`` (default) draws from a multivariate normal
  in ``log`` space fitted to the ``[damper.N]`` sets of the parameter file (the across-damper
  mean and covariance, the paper's Table 4 spread); ``--dispersion std_error`` draws each
  parameter independently from its mean set and standard error (``[damper.N.std_error]``,
  averaged over dampers).  Parameters with no spread stay at the mean.
* Landing conditions: touchdown velocity uniform in ``--velocity lo:hi`` (m/s; the drop
  height is ``v^2 / 2g``), upper (quarter-vehicle) mass uniform in ``--mass lo:hi`` (kg).
* Each sample starts 1 mm above the ground at its touchdown velocity and runs 0.35 s.
* Outputs per sample: peak main-strut force (compression, N), peak aux-strut force (tension,
  N), maximum stroke (m), peak body acceleration (m/s^2), rebound (m, maximum stroke minus
  the following minimum), cavitation (any vapour > 1 mm^3), bottoming (stroke within 1 mm of
  the end).  Statistics: mean, standard deviation, 1/50/99 % quantiles, and the probability
  of exceeding ``--limit name=value`` limits.
* Local sensitivities ``d log(output) / d log(parameter)`` at the mean by forward-mode
  autodiff, ranked, and cross-checked against standardised regression coefficients of the
  samples.
* Batches are streamed: only the per-sample outputs (7 numbers) and a reservoir of at most
  ``ENVELOPE_SAMPLES`` time histories are kept, so memory stays flat in ``n``.  Every finished
  batch is written to ``DIR/.batches``; ``--resume`` skips them.  Samples whose solve fails
  are counted and listed with their parameters, never folded into the statistics.

Devices: each batch is split into one block of ``--batch`` samples per device; each block is
placed on its device (``jax.device_put``) and the same single-device compiled program runs on
every device concurrently (JAX dispatches asynchronously).  Every device runs the same batch
width on the samples it would get alone, so the results are identical to the last bit
whatever the number of devices (tested with two forced host devices).  An SPMD program over a
``jax.sharding`` mesh (``NamedSharding`` or ``shard_map``) was tried first: it compiles
differently from the single-device program and changed results at ~3e-6 relative.  On several hosts call
``jax.distributed.initialize()`` before ``main()`` (e.g. ``python -c "import jax;
jax.distributed.initialize(); from lsdjax.sweep import main; main()" ...``) and every process
runs the same command; each process then simulates on its local devices
(``jax.local_devices()``). Splitting batches between hosts (by ``jax.process_index()``) and
merging their ``.batches`` folders is not implemented yet.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ._errors import LsdjaxError

OUTPUTS = ("peak_main_force_N", "peak_aux_force_N", "max_stroke_m", "peak_accel_m_s2", "rebound_m", "cavitation", "bottomed_out")
SPREAD_PARAMS = ("air_content", "liquid_bulk_modulus_Pa", "bulk_modulus_slope", "friction_rate_N_m",
                 "friction_rate_slope_N_m_Pa", "friction_threshold_m", "stick_damping_N_s_m", "discharge_coefficient")
HORIZON_S = 0.35
SAVE_HZ = 2000.0
GAP_M = 1.0e-3
ENVELOPE_SAMPLES = 2000


@dataclasses.dataclass(frozen=True)
class Samples:
    """Sampled inputs, one row per sample (numpy)."""

    damper: dict  # name -> (n,)
    velocity_m_s: np.ndarray
    upper_mass_kg: np.ndarray

    def row(self, i):
        return {**{k: float(v[i]) for k, v in self.damper.items()}, "velocity_m_s": float(self.velocity_m_s[i]),
                "upper_mass_kg": float(self.upper_mass_kg[i])}


def draw_samples(pset, n: int, seed: int, velocity, mass, dispersion: str = "covariance") -> Samples:
    """Draw ``n`` samples (deterministic in ``seed``; independent of batch size and devices)."""
    from .params import IDENTIFIED

    rng = np.random.Generator(np.random.PCG64(seed))
    mean = {k: float(getattr(pset.mean, k)) for k in IDENTIFIED}
    logs = np.log(np.array([mean[k] for k in SPREAD_PARAMS]))
    if dispersion == "covariance":
        if len(pset.dampers) < 2:
            raise LsdjaxError("--dispersion covariance needs at least two [damper.N] tables; use --dispersion std_error")
        x = np.log(np.array([[float(getattr(d, k)) for k in SPREAD_PARAMS] for d in pset.dampers.values()]))
        cov = np.cov(x, rowvar=False)
        z = rng.multivariate_normal(np.zeros(len(SPREAD_PARAMS)), cov, size=n, method="eigh")
    elif dispersion == "std_error":
        rel = np.array([np.mean([pset.std_error.get(d, {}).get(k, 0.0) for d in pset.dampers]) / mean[k] if pset.dampers else 0.0
                        for k in SPREAD_PARAMS])
        if not np.any(rel > 0):
            raise LsdjaxError("--dispersion std_error: the parameter file has no standard errors ([damper.N.std_error])")
        z = rng.standard_normal((n, len(SPREAD_PARAMS))) * rel
    else:
        raise LsdjaxError(f"--dispersion {dispersion!r}: choose covariance or std_error")
    vals = np.exp(logs[None, :] + z)
    vals[:, SPREAD_PARAMS.index("discharge_coefficient")] = np.clip(vals[:, SPREAD_PARAMS.index("discharge_coefficient")], 0.05, 0.999)
    damper = {k: vals[:, i] for i, k in enumerate(SPREAD_PARAMS)}
    v = rng.uniform(velocity[0], velocity[1], size=n)
    m = rng.uniform(mass[0], mass[1], size=n)
    return Samples(damper, v, m)


def _one_landing(landing, base, dvals, velocity, mass, forward_mode: bool = False):
    """One sample: ``(outputs vector, ok, envelope series)``; ``dvals`` maps damper parameter names to scalars."""
    import diffrax
    import jax.numpy as jnp

    from .params import DamperParams, VehicleParams
    from .solver import SolverConfig, solve
    from .systems import max_stroke_m

    ts = jnp.linspace(0.0, HORIZON_S, int(HORIZON_S * SAVE_HZ) + 1)
    d = DamperParams(**{**{f.name: getattr(base.damper, f.name) for f in dataclasses.fields(DamperParams)}, **dvals})
    vfields = {f.name: getattr(base.vehicle, f.name) for f in dataclasses.fields(VehicleParams)}
    p = base.replace(damper=d, vehicle=VehicleParams(**{**vfields, "upper_mass_kg": mass}))
    sol = solve(landing, p, landing.initial_state(p, GAP_M, velocity), 0.0, HORIZON_S, ts, SolverConfig(max_steps=20_000),
                adjoint=diffrax.ForwardMode() if forward_mode else None)
    o = sol.outputs
    s = o["stroke_m"]
    i_max = jnp.argmax(s)
    after = jnp.where(jnp.arange(s.shape[0]) >= i_max, s, jnp.inf)
    outs = jnp.stack([
        -jnp.min(o["main_force_N"]), jnp.max(o["aux_force_N"]), jnp.max(s), jnp.max(o["accel_m_s2"]),
        s[i_max] - jnp.min(after),
        (jnp.max(jnp.maximum(o["vapor1_m3"], o["vapor2_m3"])) > 1e-9).astype(jnp.float64),
        (jnp.max(s) > max_stroke_m(p) - 1e-3).astype(jnp.float64),
    ])
    ok = (sol.result == diffrax.RESULTS.successful) & jnp.all(jnp.isfinite(outs))
    return outs, ok, jnp.stack([o["main_force_N"][::4], s[::4]])


def _simulate_batch(landing, base, dvals, velocity, mass):
    """jit(vmap) over samples; compiled once per model and batch width (parameters are arguments)."""
    import equinox as eqx
    import jax

    global _BATCH_JIT
    if _BATCH_JIT is None:
        _BATCH_JIT = eqx.filter_jit(lambda lnd, b, dv, v, m: jax.vmap(lambda x, y, z: _one_landing(lnd, b, x, y, z))(dv, v, m))
    return _BATCH_JIT(landing, base, dvals, velocity, mass)


_BATCH_JIT = None


def envelope_times():
    return np.linspace(0.0, HORIZON_S, int(HORIZON_S * SAVE_HZ) + 1)[::4]


def run_batches(samples: Samples, base, *, batch: int, out_dir: Path, resume: bool, progress=None):
    """Simulate every sample in batches sharded across devices; returns (outputs, ok, envelope series, indices)."""
    import jax
    import jax.numpy as jnp

    from .systems import Landing

    n = len(samples.velocity_m_s)
    devices = jax.local_devices()
    # ``batch`` is per device: every device always runs a vmapped batch of the same width, on the
    # same samples it would get alone, so results match to the last bit whatever the device count
    # (XLA's vectorised code, and so the last ulp of a transcendental, can depend on batch width).
    batch = batch * len(devices)
    landing, t_env = Landing(), envelope_times()

    def fn(dv, v, m):
        return _simulate_batch(landing, base, dv, v, m)

    bdir = out_dir / ".batches"
    bdir.mkdir(parents=True, exist_ok=True)
    outputs = np.full((n, len(OUTPUTS)), np.nan)
    ok = np.zeros(n, bool)
    n_env = min(n, ENVELOPE_SAMPLES)  # time histories kept: the first n_env samples
    env = np.zeros((n_env, 2, len(t_env)))
    per = batch // len(devices)
    for b0 in range(0, n, batch):
        path = bdir / f"batch_{b0:08d}_{batch}.npz"
        idx = np.arange(b0, min(b0 + batch, n))
        if resume and path.exists():
            data = np.load(path)
            o, good, ser = data["outputs"], data["ok"], data["series"]
        else:
            take = np.concatenate([idx, np.full(batch - len(idx), idx[-1])])  # pad the last batch
            futures = []
            for j, dev in enumerate(devices):  # one block per device, dispatched asynchronously
                blk = take[j * per:(j + 1) * per]
                futures.append(fn({name: jax.device_put(jnp.asarray(v[blk]), dev) for name, v in samples.damper.items()},
                                  jax.device_put(jnp.asarray(samples.velocity_m_s[blk]), dev),
                                  jax.device_put(jnp.asarray(samples.upper_mass_kg[blk]), dev)))
            o, good, ser = (np.concatenate([np.asarray(f[i]) for f in futures])[: len(idx)] for i in range(3))
            ser = ser[idx < n_env]
            tmp = path.with_name(path.stem + ".tmp.npz")
            np.savez(tmp, outputs=o, ok=good, series=ser)
            os.replace(tmp, path)
        outputs[idx], ok[idx] = o, good
        env[idx[idx < n_env]] = ser
        if progress:
            progress(min(b0 + batch, n), n, int(np.sum(~ok[: min(b0 + batch, n)])))
    return outputs, ok, env, t_env, len(devices)


def statistics(outputs, ok, limits: dict):
    """Mean, std, 1/50/99 % quantiles of each output over the successful samples; exceedance probabilities."""
    good = outputs[ok]
    stats = {}
    for j, name in enumerate(OUTPUTS):
        x = good[:, j]
        stats[name] = {"mean": float(np.mean(x)), "std": float(np.std(x, ddof=1)) if len(x) > 1 else 0.0,
                       "q01": float(np.quantile(x, 0.01)), "q50": float(np.quantile(x, 0.5)), "q99": float(np.quantile(x, 0.99))}
    exceed = {}
    for key, lim in limits.items():
        j = OUTPUTS.index(LIMIT_ALIASES.get(key, key))
        exceed[key] = {"limit": lim, "probability": float(np.mean(good[:, j] > lim)), "count": int(np.sum(good[:, j] > lim))}
    return stats, exceed


LIMIT_ALIASES = {"force_N": "peak_main_force_N", "aux_force_N": "peak_aux_force_N", "stroke_m": "max_stroke_m",
                 "accel_m_s2": "peak_accel_m_s2"}


def sensitivities(base, velocity_m_s: float, mass_kg: float):
    """``d log(output) / d log(parameter)`` at the mean set and the middle landing condition (forward-mode autodiff)."""
    import jax
    import jax.numpy as jnp

    from .systems import Landing

    landing = Landing()
    names = SPREAD_PARAMS + ("velocity_m_s", "upper_mass_kg")
    x0 = jnp.asarray([float(getattr(base.damper, k)) for k in SPREAD_PARAMS] + [velocity_m_s, mass_kg])

    def outs(logx):
        x = jnp.exp(logx)
        d = {k: x[i] for i, k in enumerate(SPREAD_PARAMS)}
        o, _, _ = _one_landing(landing, base, d, x[-2], x[-1], forward_mode=True)
        return jnp.log(o[:5])

    jac = np.asarray(jax.jit(jax.jacfwd(outs))(jnp.log(x0)))
    return {OUTPUTS[j]: {names[i]: float(jac[j, i]) for i in range(len(names))} for j in range(5)}


def regression_check(samples: Samples, outputs, ok):
    """Standardised regression coefficients of log outputs on log inputs (the sample-based counterpart)."""
    x = np.column_stack([np.log(samples.damper[k]) for k in SPREAD_PARAMS] + [np.log(samples.velocity_m_s), np.log(samples.upper_mass_kg)])[ok]
    names = SPREAD_PARAMS + ("velocity_m_s", "upper_mass_kg")
    out = {}
    for j in range(5):
        y = np.log(outputs[ok, j])
        xc = x - x.mean(0)
        keep = xc.std(0) > 0
        coef = np.zeros(x.shape[1])
        coef[keep] = np.linalg.lstsq(xc[:, keep], y - y.mean(), rcond=None)[0]
        out[OUTPUTS[j]] = {names[i]: float(coef[i]) for i in range(len(names))}
    return out


def _range(text: str, what: str):
    try:
        lo, hi = (float(x) for x in text.split(":"))
    except ValueError:
        raise LsdjaxError(f"--{what} {text!r}: expected lo:hi") from None
    if not (0 < lo <= hi and np.isfinite(hi)):
        raise LsdjaxError(f"--{what} {text!r}: need 0 < lo <= hi")
    return lo, hi


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lsdjax.sweep", description="Dispersion sweep of landing loads.")
    ap.add_argument("--params", default=None, help="params.toml from lsdjax.fit")
    ap.add_argument("--config", default=None, help="any lsd-params/1 file (default configs/paper.toml)")
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--velocity", default="0.5:3.0", help="touchdown velocity range lo:hi [m/s]")
    ap.add_argument("--mass", default="44.5:44.5", help="upper (quarter-vehicle) mass range lo:hi [kg]")
    ap.add_argument("--dispersion", default="covariance", choices=("covariance", "std_error"))
    ap.add_argument("--limit", action="append", default=[], help="name=value, e.g. force_N=6000 (repeatable)")
    ap.add_argument("--batch", type=int, default=256, help="samples per device per batch")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="out/sweep")
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args(argv)
    try:
        return _run(args)
    except KeyboardInterrupt:
        print("\ninterrupted: rerun with --resume to keep the finished batches", file=sys.stderr)
        return 130
    except LsdjaxError as err:
        print(f"lsdjax.sweep: error: {err}", file=sys.stderr)
        return 2


def _run(args) -> int:
    import tomli_w

    from .fit.__main__ import enable_compilation_cache
    from .params import default_config_path, load_parameter_set
    from . import plots

    enable_compilation_cache()
    t0 = time.perf_counter()
    if args.n < 2:
        raise LsdjaxError("--n must be at least 2")
    cfg = Path(args.params or args.config or default_config_path())
    pset = load_parameter_set(cfg)
    base = pset.parameters("mean")
    velocity, mass = _range(args.velocity, "velocity"), _range(args.mass, "mass")
    limits = {}
    for item in args.limit:
        key, _, value = item.partition("=")
        if LIMIT_ALIASES.get(key, key) not in OUTPUTS[:5]:
            raise LsdjaxError(f"--limit {item!r}: known names are {sorted(LIMIT_ALIASES) + list(OUTPUTS[:5])}")
        try:
            limits[key] = float(value)
        except ValueError:
            raise LsdjaxError(f"--limit {item!r}: {value!r} is not a number") from None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    import jax

    meta = json.dumps([str(cfg.resolve()), args.n, args.velocity, args.mass, args.dispersion, args.seed, args.batch, len(jax.devices())])
    if args.resume and (out / ".batches" / "meta.json").exists() and (out / ".batches" / "meta.json").read_text() != meta:
        raise LsdjaxError(f"--resume: {out}/.batches belongs to a sweep with other options")
    if not args.resume:
        import shutil

        shutil.rmtree(out / ".batches", ignore_errors=True)
    (out / ".batches").mkdir(exist_ok=True)
    (out / ".batches" / "meta.json").write_text(meta)
    samples = draw_samples(pset, args.n, args.seed, velocity, mass, args.dispersion)
    tty = sys.stderr.isatty()

    def progress(done, total, failed):
        line = f"[{time.perf_counter() - t0:6.1f} s] simulated {done}/{total} landings, {failed} failed"
        sys.stderr.write(("\r" + line) if tty else line + "\n")
        sys.stderr.flush()

    outputs, ok, env, t_env, n_dev = run_batches(samples, base, batch=args.batch, out_dir=out, resume=args.resume, progress=progress)
    if tty:
        sys.stderr.write("\n")
    if not np.any(ok):
        raise LsdjaxError("every sample failed to integrate; nothing to report")
    stats, exceed = statistics(outputs, ok, limits)
    sens = sensitivities(base, float(np.mean(velocity)), float(np.mean(mass)))
    reg = regression_check(samples, outputs, ok)
    failures = [samples.row(i) for i in np.flatnonzero(~ok)]
    t_sim = time.perf_counter() - t0
    summary = {
        "format": "lsd-sweep/1", "params": str(cfg), "n": args.n, "succeeded": int(np.sum(ok)), "failed": int(np.sum(~ok)),
        "failures": failures[:100], "dispersion": args.dispersion, "velocity_m_s": list(velocity), "upper_mass_kg": list(mass),
        "seed": args.seed, "devices": n_dev, "wall_time_s": t_sim, "statistics": stats, "exceedance": exceed,
        "sensitivity_dlog_dlog": sens, "regression_dlog_dlog": reg,
    }
    tmp = out / "summary.toml.tmp"
    tmp.write_text(tomli_w.dumps(summary))
    os.replace(tmp, out / "summary.toml")
    np.savez(out / "samples.npz", outputs=outputs, ok=ok, velocity_m_s=samples.velocity_m_s, upper_mass_kg=samples.upper_mass_kg,
             output_names=np.array(OUTPUTS), **{f"damper_{k}": v for k, v in samples.damper.items()})
    plots.sweep_figures(outputs[ok], OUTPUTS, env[ok[: len(env)]], t_env, sens, out)
    print(f"{int(np.sum(ok))}/{args.n} landings on {n_dev} device(s) in {t_sim:.1f} s; failed: {int(np.sum(~ok))}")
    for name in OUTPUTS:
        s = stats[name]
        print(f"  {name:20s} mean {s['mean']:10.4g}  std {s['std']:10.4g}  q01 {s['q01']:10.4g}  q50 {s['q50']:10.4g}  q99 {s['q99']:10.4g}")
    for key, e in exceed.items():
        print(f"  P({key} > {e['limit']:g}) = {e['probability']:.4f} ({e['count']} samples)")
    top = sorted(sens["peak_main_force_N"].items(), key=lambda kv: -abs(kv[1]))[:4]
    print("  peak main force sensitivity (dlog/dlog): " + ", ".join(f"{k} {v:+.3f}" for k, v in top))
    return 0


if __name__ == "__main__":
    sys.exit(main())
