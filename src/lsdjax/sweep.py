"""Dispersion sweeps: ``python -m lsdjax.sweep``.

Samples damper parameters from a fitted dispersion and landing conditions from ranges,
simulates every sample with the full 3-DOF model in vmapped batches laid across all JAX
devices, and reports the spread of the landing loads.

* Damper parameters: ``--dispersion covariance`` (default) draws from a multivariate normal
  in ``log`` space fitted to the ``[damper.N]`` sets of the parameter file (the across-damper
  mean and covariance, the paper's Table 4 spread); ``--dispersion std_error`` draws each
  parameter independently from its mean set and standard error (``[damper.N.std_error]``,
  averaged over dampers).  Parameters with no spread stay at the mean.
* Landing conditions: touchdown velocity uniform in ``--velocity lo:hi`` (m/s), or the drop
  height uniform in ``--height lo:hi`` (m; touchdown at ``sqrt(2 g h)``); upper
  (quarter-vehicle) mass uniform in ``--mass lo:hi`` (kg).
* Each sample starts 1 mm above the ground at its touchdown velocity and runs 0.35 s, at the
  solver tolerance ``--rtol`` (default 1e-5, ten times looser than a single simulation's: on
  10,000 samples it moves every statistic by less than 1e-3 of its Monte Carlo standard error
  and saves 15 % of the time; benchmarks/RESULTS.md).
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

Blocks, devices and hosts: the samples are cut into blocks of one width (``--batch``, evened
out, in order of touchdown velocity; :func:`plan_blocks`).  Blocks go one per local device,
placed with ``jax.device_put``, and the same single-device compiled program runs on every
device concurrently (JAX dispatches asynchronously).  The plan never depends on the hardware,
so every sample is computed at the same position of the same program whatever the number of
devices or processes: results are identical to the last bit (tested with two forced host
devices and with two processes).  An SPMD program over a ``jax.sharding`` mesh
(``NamedSharding`` or ``shard_map``) was tried first: it compiles differently from the
single-device program and changed results at ~3e-6 relative.

Several hosts share one sweep through a common ``--out`` folder (a shared file system):
process ``p`` of ``P`` computes every ``P``-th block and writes its block files;
process 0 then waits for the others' files, merges them and writes the summary.  ``P`` and
``p`` come from ``jax.process_count()``/``jax.process_index()`` (``--distributed`` calls
``jax.distributed.initialize()``, which detects SLURM, Open MPI and Cloud TPU clusters) or
are given as ``--process-count``/``--process-index`` (any launcher, no JAX collectives
needed).  A process that dies can be rerun alone with the same options: the finished block
files are kept (several processes imply ``--resume``).  docs/sweep.md has the commands.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from .errors import LsdjaxError

OUTPUTS = ("peak_main_force_N", "peak_aux_force_N", "max_stroke_m", "peak_accel_m_s2", "rebound_m", "cavitation", "bottomed_out")
SPREAD_PARAMS = ("air_content", "liquid_bulk_modulus_Pa", "bulk_modulus_slope", "friction_rate_N_m",
                 "friction_rate_slope_N_m_Pa", "friction_threshold_m", "stick_damping_N_s_m", "discharge_coefficient")
HORIZON_S = 0.35
SAVE_HZ = 2000.0
GAP_M = 1.0e-3
ENVELOPE_SAMPLES = 2000
RTOL = 1e-5  # the solver's error on the statistics is < 1e-3 of their sampling error (benchmarks/RESULTS.md)


@dataclasses.dataclass(frozen=True)
class Samples:
    """Sampled inputs, one row per sample (numpy)."""

    damper: dict  # name -> (n,)
    velocity_m_s: np.ndarray
    upper_mass_kg: np.ndarray

    def row(self, i):
        return {**{k: float(v[i]) for k, v in self.damper.items()}, "velocity_m_s": float(self.velocity_m_s[i]),
                "upper_mass_kg": float(self.upper_mass_kg[i])}


def draw_samples(pset, n: int, seed: int, velocity, mass, dispersion: str = "covariance", height=None) -> Samples:
    """Draw ``n`` samples (deterministic in ``seed``; independent of batch size and devices).

    ``height`` (lo, hi) [m], if given, replaces ``velocity``: the free-fall drop height is
    uniform and the touchdown velocity is ``sqrt(2 g h)`` with the parameter set's gravity.
    """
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
    if height is not None:
        g = float(pset.parameters("mean").vehicle.gravity_m_s2)
        v = np.sqrt(2.0 * g * rng.uniform(height[0], height[1], size=n))
    else:
        v = rng.uniform(velocity[0], velocity[1], size=n)
    m = rng.uniform(mass[0], mass[1], size=n)
    return Samples(damper, v, m)


def _one_landing(landing, base, dvals, velocity, mass, forward_mode: bool = False, rtol: float = RTOL):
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
    sol = solve(landing, p, landing.initial_state(p, GAP_M, velocity), 0.0, HORIZON_S, ts,
                SolverConfig(rtol=rtol, atol=rtol * 1e-2, max_steps=20_000), adjoint=diffrax.ForwardMode() if forward_mode else None)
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


class _Constant:
    """A pytree as a hashable compile-time constant: equal when its structure and every leaf's
    dtype, shape and bytes are equal (the key is computed once, when made)."""

    def __init__(self, tree):
        import jax

        leaves, treedef = jax.tree_util.tree_flatten(tree)
        self.tree = tree
        arrays = [np.asarray(x) for x in leaves]
        self.key = (str(treedef),) + tuple((a.dtype.str, a.shape, a.tobytes()) for a in arrays)

    def __hash__(self):
        return hash(self.key)

    def __eq__(self, other):
        return isinstance(other, _Constant) and self.key == other.key


@functools.lru_cache(maxsize=4)
def _batch_program(landing: _Constant, base: _Constant, rtol: float):
    """jit(vmap) over samples of one parameter set: ``fn(dvals, velocity, mass)``.

    The base parameter set is a compile-time constant (XLA folds the geometry and the fixed
    parameters: about 8 % faster than passing it as an argument, measured at batch 256), so
    one program is compiled per model, base set, tolerance and batch width and kept for the
    process (the four most recently used; the model and the base set are keyed by value).
    """
    import jax

    return jax.jit(jax.vmap(lambda x, y, z: _one_landing(landing.tree, base.tree, x, y, z, rtol=rtol)))


def _simulate_batch(landing, base, dvals, velocity, mass, rtol: float = RTOL):
    """One call of :func:`_batch_program` (tests and benchmarks; ``run_batches`` keeps the program)."""
    return _batch_program(_Constant(landing), _Constant(base), float(rtol))(dvals, velocity, mass)


def envelope_times():
    return np.linspace(0.0, HORIZON_S, int(HORIZON_S * SAVE_HZ) + 1)[::4]


def plan_blocks(velocity_m_s, batch: int):
    """Split the samples into blocks of equal width (one vmapped program call each).

    The samples are taken in order of touchdown velocity (which sets most of the step count:
    a vmapped batch runs until its slowest member ends, so similar members waste less), and
    the number of blocks is ``ceil(n / batch)`` with the width evened out to
    ``ceil(n / blocks)`` (so at most ``blocks - 1`` padded slots instead of up to ``batch - 1``).
    The plan depends on the samples and ``batch`` only, never on the devices or processes,
    so every sample is computed in the same program at the same position whatever the
    hardware: results are identical to the last bit.  Returns ``(width, [index arrays])``.
    """
    n = len(velocity_m_s)
    order = np.argsort(np.asarray(velocity_m_s), kind="stable")
    n_blocks = -(-n // batch)
    width = -(-n // n_blocks)
    return width, [order[k * width:(k + 1) * width] for k in range(n_blocks) if k * width < n]


def run_batches(samples: Samples, base, *, batch: int, out_dir: Path, resume: bool, progress=None, rtol: float = RTOL,
                process_index: int = 0, process_count: int = 1, wait_s: float = 86400.0, landing=None):
    """Simulate every sample, block by block, on all local devices; returns ``(outputs, ok, envelopes, t_env, n_devices)``.

    Blocks (see :func:`plan_blocks`) go ``len(jax.local_devices())`` at a time, one per device,
    dispatched asynchronously so the devices run concurrently.  Each finished block is written
    to ``out_dir/.batches/block_K_W.npz``; with ``resume`` existing block files are reused.

    Several processes (hosts) share the work through the block files in a common ``out_dir``:
    process ``p`` of ``P`` computes the blocks ``k`` with ``k % P == p``.  Processes
    other than 0 return ``None`` after their share; process 0 then waits (up to ``wait_s``) for
    the others' block files and merges them.
    """
    import jax
    import jax.numpy as jnp

    from .systems import Landing

    if not 0 <= process_index < process_count:
        raise LsdjaxError(f"process index {process_index} is outside 0..{process_count - 1}")
    n = len(samples.velocity_m_s)
    devices = jax.local_devices()
    landing, t_env = (Landing() if landing is None else landing), envelope_times()
    width, blocks = plan_blocks(samples.velocity_m_s, batch)
    program = _batch_program(_Constant(landing), _Constant(base), float(rtol))
    bdir = out_dir / ".batches"
    bdir.mkdir(parents=True, exist_ok=True)
    n_env = min(n, ENVELOPE_SAMPLES)  # time histories kept: the first n_env samples
    outputs = np.full((n, len(OUTPUTS)), np.nan)
    ok = np.zeros(n, bool)
    env = np.zeros((n_env, 2, len(t_env)))
    done = np.zeros(len(blocks), bool)

    def path(k):
        return bdir / f"block_{k:06d}_{width}.npz"

    def take(k, data):
        idx = blocks[k]
        outputs[idx], ok[idx] = data["outputs"], data["ok"]
        env[idx[idx < n_env]] = data["series"]  # the block file keeps only these samples' histories
        done[k] = True
        if progress:
            progress(int(sum(len(blocks[j]) for j in np.flatnonzero(done))), n, int(np.sum(~ok[np.concatenate([blocks[j] for j in np.flatnonzero(done)])])))

    # blocks are dealt to processes by index alone (hosts may differ in their device counts),
    # then each process runs its own blocks one per local device at a time
    mine = [k for k in range(len(blocks)) if k % process_count == process_index]
    for group in (mine[i:i + len(devices)] for i in range(0, len(mine), len(devices))):
        if resume and all(path(k).exists() for k in group):
            for k in group:
                take(k, np.load(path(k)))
            continue
        futures = []
        for k, dev in zip(group, devices):  # one block per device, dispatched asynchronously
            idx = blocks[k]
            sel = np.concatenate([idx, np.full(width - len(idx), idx[-1])])  # pad a short block to the common width
            on = jax.sharding.SingleDeviceSharding(dev)
            futures.append(program({name: jax.device_put(jnp.asarray(v[sel]), on) for name, v in samples.damper.items()},
                                           jax.device_put(jnp.asarray(samples.velocity_m_s[sel]), on),
                                           jax.device_put(jnp.asarray(samples.upper_mass_kg[sel]), on)))
        for k, f in zip(group, futures):
            m = len(blocks[k])
            data = {"outputs": np.asarray(f[0])[:m], "ok": np.asarray(f[1])[:m], "series": np.asarray(f[2])[:m][blocks[k] < n_env]}
            tmp = path(k).with_name(path(k).stem + ".tmp.npz")
            np.savez(tmp, **data)
            os.replace(tmp, path(k))
            take(k, data)
    if process_index != 0:
        return None
    deadline = time.monotonic() + wait_s
    while not done.all():  # the other processes' blocks
        for k in np.flatnonzero(~done):
            if path(k).exists():
                take(k, np.load(path(k)))
        if done.all():
            break
        if time.monotonic() > deadline:
            missing = np.flatnonzero(~done)
            owners = sorted({int(k % process_count) for k in missing})
            raise LsdjaxError(f"{len(missing)} block(s) of {bdir} never arrived (e.g. {path(missing[0]).name}) from process(es) {owners}")
        time.sleep(1.0)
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


def sensitivities(base, velocity_m_s: float, mass_kg: float, landing=None):
    """``d log(output) / d log(parameter)`` at the mean set and the middle landing condition (forward-mode autodiff)."""
    import jax
    import jax.numpy as jnp

    from .systems import Landing

    landing = Landing() if landing is None else landing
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
    ap.add_argument("--velocity", default="0.5:3.0", help="touchdown velocity range lo:hi [m/s], uniform")
    ap.add_argument("--height", default=None, help="drop height range lo:hi [m], uniform (replaces --velocity)")
    ap.add_argument("--mass", default="44.5:44.5", help="upper (quarter-vehicle) mass range lo:hi [kg]")
    ap.add_argument("--dispersion", default="covariance", choices=("covariance", "std_error"))
    ap.add_argument("--limit", action="append", default=[], help="name=value, e.g. force_N=6000 (repeatable)")
    ap.add_argument("--batch", type=int, default=1024, help="block width: samples per vmapped call on one device (evened out over the blocks)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="out/sweep")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--rtol", type=float, default=RTOL, help="solver relative tolerance on the scaled state (atol = rtol/100)")
    ap.add_argument("--distributed", action="store_true", help="call jax.distributed.initialize() first (cluster auto-detection)")
    ap.add_argument("--process-index", type=int, default=None, help="this process's share of the blocks (default jax.process_index())")
    ap.add_argument("--process-count", type=int, default=None, help="number of processes sharing --out (default jax.process_count())")
    ap.add_argument("--wait-s", type=float, default=86400.0, help="how long process 0 waits for the other processes' blocks")
    args = ap.parse_args(argv)
    from ._cli import run_cli

    return run_cli(lambda: _run(args), "lsdjax.sweep", lambda text: print(text, file=sys.stderr),
                   interrupted="\ninterrupted: rerun with --resume to keep the finished blocks")


def _landing_of(pset):
    """The landing model of a parameter file: the paper's, plus the catalogue effects the file
    carries (:func:`lsdjax.catalogue.effects_of`, e.g. an improved model from lsdjax.diagnose).
    Returns ``(landing, effects)``; ``landing`` is ``None`` for the paper's model.  Sensor
    dynamics and an asymmetric (tilted) landing act on recordings and across legs, not on one
    quarter vehicle's loads: the sweep leaves them out and says so."""
    from .catalogue import CATALOGUE, build_variant, effects_of

    effects = effects_of(pset)
    if not effects:
        return None, {}
    left_out = [n for n in effects if CATALOGUE[n].where in ("sensors", "initial")]
    if left_out:
        print(f"lsdjax.sweep: {', '.join(left_out)} from {pset.source} left out: they do not act on one quarter "
              "vehicle's loads", file=sys.stderr)
    kept = {n: v for n, v in effects.items() if n not in left_out}
    return (build_variant(kept).landing if kept else None), kept


def _run(args) -> int:
    import tomli_w

    from ._cli import enable_compilation_cache
    from .params import default_config_path, load_parameter_set
    from . import plots

    enable_compilation_cache()
    t0 = time.perf_counter()
    if args.n < 2:
        raise LsdjaxError("--n must be at least 2")
    cfg = Path(args.params or args.config or default_config_path())
    pset = load_parameter_set(cfg)
    base = pset.parameters("mean")
    landing, effects = _landing_of(pset)
    velocity, mass = _range(args.velocity, "velocity"), _range(args.mass, "mass")
    height = _range(args.height, "height") if args.height else None
    if height is not None:
        g = float(base.vehicle.gravity_m_s2)
        velocity = (float(np.sqrt(2 * g * height[0])), float(np.sqrt(2 * g * height[1])))
    limits = {}
    for item in args.limit:
        key, _, value = item.partition("=")
        if LIMIT_ALIASES.get(key, key) not in OUTPUTS[:5]:
            raise LsdjaxError(f"--limit {item!r}: known names are {sorted(LIMIT_ALIASES) + list(OUTPUTS[:5])}")
        try:
            limits[key] = float(value)
        except ValueError:
            raise LsdjaxError(f"--limit {item!r}: {value!r} is not a number") from None
    if not (1e-10 <= args.rtol <= 1e-3):
        raise LsdjaxError(f"--rtol {args.rtol:g}: choose a value in [1e-10, 1e-3]")
    import jax

    if args.distributed:
        jax.distributed.initialize()
    proc = jax.process_index() if args.process_index is None else args.process_index
    nproc = jax.process_count() if args.process_count is None else args.process_count
    if not (nproc >= 1 and 0 <= proc < nproc):
        raise LsdjaxError(f"--process-index {proc} / --process-count {nproc}: need 0 <= index < count")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bdir = out / ".batches"
    meta = json.dumps([str(cfg.resolve()), args.n, args.velocity, args.mass, args.dispersion, args.seed, args.batch, args.rtol, args.height,
                       effects])
    old_meta = (bdir / "meta.json").read_text() if (bdir / "meta.json").exists() else None
    if old_meta is not None and old_meta != meta and (args.resume or nproc > 1):
        raise LsdjaxError(f"{'--resume' if args.resume else '--process-count'}: {bdir} belongs to a sweep with other options"
                          + ("" if args.resume else "; give every process the same options and a fresh --out"))
    if not args.resume and nproc == 1:
        import shutil

        shutil.rmtree(bdir, ignore_errors=True)
    bdir.mkdir(exist_ok=True)
    tmp_meta = bdir / f"meta.json.{proc}.tmp"
    tmp_meta.write_text(meta)
    os.replace(tmp_meta, bdir / "meta.json")
    samples = draw_samples(pset, args.n, args.seed, velocity, mass, args.dispersion, height=height)
    tty = sys.stderr.isatty()

    def progress(done, total, failed):
        line = f"[{time.perf_counter() - t0:6.1f} s] simulated {done}/{total} landings, {failed} failed"
        sys.stderr.write(("\r" + line) if tty else line + "\n")
        sys.stderr.flush()

    result = run_batches(samples, base, batch=args.batch, out_dir=out, resume=args.resume or nproc > 1, progress=progress,
                         rtol=args.rtol, process_index=proc, process_count=nproc, wait_s=args.wait_s, landing=landing)
    if tty:
        sys.stderr.write("\n")
    if result is None:
        print(f"process {proc} of {nproc}: its blocks are in {bdir}; process 0 writes the summary")
        return 0
    outputs, ok, env, t_env, n_dev = result
    if not np.any(ok):
        raise LsdjaxError("every sample failed to integrate; nothing to report")
    stats, exceed = statistics(outputs, ok, limits)
    sens = sensitivities(base, float(np.mean(velocity)), float(np.mean(mass)), landing)
    reg = regression_check(samples, outputs, ok)
    failures = [samples.row(i) for i in np.flatnonzero(~ok)]
    t_sim = time.perf_counter() - t0
    summary = {
        "format": "lsd-sweep/1", "params": str(cfg), "effects": effects, "n": args.n, "succeeded": int(np.sum(ok)), "failed": int(np.sum(~ok)),
        "failures": failures[:100], "dispersion": args.dispersion, "velocity_m_s": list(velocity), "upper_mass_kg": list(mass),
        **({"drop_height_m": list(height)} if height is not None else {}),
        "seed": args.seed, "devices": n_dev, "processes": nproc, "rtol": args.rtol, "wall_time_s": t_sim, "statistics": stats, "exceedance": exceed,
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
