"""Dispersion sweeps of landing loads: :func:`sweep` (also ``lsdjax.sweep(...)``) and ``python -m lsdjax.sweep``.

Samples damper parameters from a fitted dispersion and landing conditions from ranges,
simulates every sample with the full 3-DOF model in vmapped batches laid across all JAX
devices (and hosts), and reports the spread of the landing loads::

    import lsdjax
    sw = lsdjax.sweep("out/fit/params.toml", 1000, velocity=(0.5, 3.0), limits={"force_N": 6000})
    sw.summary["peak_main_force_N"]["q99"], sw.samples["max_stroke_m"], sw.sensitivities
    sw.save("out/sweep")  # summary.toml, samples.npz, figures: what the command line writes

* Damper parameters: ``dispersion="covariance"`` (default) draws from a multivariate normal in
  log space fitted to the ``[damper.N]`` sets of the parameter file (the across-damper mean and
  covariance, the paper's Table 4 spread); ``"std_error"`` draws each parameter independently
  from its mean set and standard error (``[damper.N.std_error]``, averaged over dampers).
  Parameters with no spread stay at the mean.
* Landing conditions: touchdown velocity uniform in ``velocity`` (m/s), or the drop height
  uniform in ``height`` (m; touchdown at ``sqrt(2 g h)``); upper (quarter-vehicle) mass uniform
  in ``mass`` (kg).
* Each sample starts 1 mm above the ground at its touchdown velocity and runs 0.35 s at the
  solver tolerance ``rtol`` (default 1e-5, ten times looser than a single simulation's; its
  effect on the statistics is measured in benchmarks/RESULTS.md).
* Outputs per sample (:data:`OUTPUTS`): peak main-strut force (compression, N), peak aux-strut
  force (tension, N), maximum stroke (m), peak body acceleration (m/s^2), rebound (m, maximum
  stroke minus the following minimum), cavitation (1 where any vapour exceeds 1 mm^3), bottoming
  (1 where the stroke comes within 1 mm of the end).
* Batches are streamed: only the per-sample outputs and at most ``envelope`` time histories are
  kept, so memory stays flat in ``n``.  With an ``out_dir`` every finished block is written to
  ``out_dir/.batches`` and ``resume=True`` skips them.  Samples whose solve fails are counted and
  listed with their parameters, never folded into the statistics.

How the blocks are laid over devices and hosts, and why results are identical to the last bit on
any of them, is in :mod:`lsdjax.sweep._execution` and docs/sweep.md.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
import os
import sys
import time
import types
from pathlib import Path

import numpy as np

from ..errors import ParameterError, SolverError
from . import _options as _opt
from ._execution import ENVELOPE_SAMPLES, finish_batches, open_batches, plan_blocks, run_batches
from ._program import CONTINUOUS, GAP_M, HORIZON_S, OUTPUTS, RTOL, SAVE_HZ, envelope_times, landing_of
from ._sampling import INPUTS, SPREAD_PARAMS, Samples, draw_samples
from ._statistics import LIMIT_ALIASES, regression_check, sensitivities, statistics

__all__ = ["CONTINUOUS", "ENVELOPE_SAMPLES", "GAP_M", "HORIZON_S", "INPUTS", "LIMIT_ALIASES", "OUTPUTS", "RTOL", "SAVE_HZ",
           "SPREAD_PARAMS", "Samples", "Sweep", "draw_samples", "envelope_times", "landing_of", "plan_blocks",
           "regression_check", "run_batches", "sensitivities", "statistics", "sweep"]

# The defaults, shared with the command line.
VELOCITY_M_S = (0.5, 3.0)
MASS_KG = (44.5, 44.5)
BATCH = 1024
RTOL_RANGE = (1e-10, 1e-3)  # tighter is below float64 round-off on the scaled state; looser changes the loads visibly
SUMMARY_FORMAT = "lsd-sweep/1"


@dataclasses.dataclass(frozen=True, repr=False)
class Sweep:
    """The result of :func:`sweep`.

    Attributes:
        summary: ``{output: {"mean", "std", "q01", "q50", "q99", "exceedance"}}`` for every name of
            :data:`OUTPUTS`, over the successful samples (the 0/1 flags' mean is their
            frequency); ``"exceedance"`` maps each limit given for that output to the share of
            successful samples above it, ``{limit: probability}``.
        samples: named ``(n,)`` numpy arrays: the inputs (:data:`INPUTS`: the spread damper
            parameters, ``velocity_m_s``, ``upper_mass_kg``), ``"ok"`` (false where the solve
            failed) and the outputs (:data:`OUTPUTS`, NaN where the solve failed).
        failed: the failed samples, ``[{"index": i, input: value, ...}]``.
        sensitivities: ``{output: {input: d log(output) / d log(input)}}`` at the mean set and
            the middle of the ranges, by autodiff, for the :data:`CONTINUOUS` outputs.
        regression: the same slopes fitted to the samples (:func:`regression_check`).
        envelope: the time histories of the first ``min(n, envelope)`` samples,
            ``{"t_s": (T,), "main_force_N": (k, T), "stroke_m": (k, T)}`` (rows of failed
            samples NaN), or ``None`` when none were kept.
        limits: the limits asked for, ``{name: limit}`` (names of :data:`OUTPUTS` or
            :data:`LIMIT_ALIASES`).
        options: what the sweep ran with: ``params`` (its source), ``effects``, ``n``, the ranges
            (``velocity_m_s``, ``upper_mass_kg``, ``drop_height_m``), ``dispersion``, ``seed``,
            ``batch``, ``rtol``, ``envelope``.
        devices, processes: the local devices and the processes that shared the blocks.
        wall_time_s: the sweep's wall time, sampling to statistics.
    """

    summary: dict
    samples: dict
    failed: list
    sensitivities: dict
    regression: dict
    envelope: dict | None
    limits: dict
    options: dict
    devices: int = 1
    processes: int = 1
    wall_time_s: float = 0.0

    @property
    def n(self) -> int:
        """The number of samples."""
        return len(self.samples["ok"])

    def __repr__(self) -> str:
        return (f"Sweep(n={self.n}, failed={len(self.failed)}, params={self.options.get('params')!r}, "
                f"outputs={list(self.summary)}, limits={self.limits})")

    def outputs(self) -> np.ndarray:
        """The outputs as one ``(n, len(OUTPUTS))`` array, columns in the order of :data:`OUTPUTS`."""
        return np.column_stack([self.samples[k] for k in OUTPUTS])

    def save(self, out_dir) -> list[Path]:
        """Write ``summary.toml``, ``samples.npz`` and the figures (histograms, envelopes, sensitivities) to ``out_dir``.

        The files the command line writes: ``summary.toml`` (format ``lsd-sweep/1``: the options,
        the counts, the first 100 failures, statistics, exceedance, both sensitivity tables),
        ``samples.npz`` (``outputs`` ``(n, 7)`` with ``output_names``, ``ok``, ``velocity_m_s``,
        ``upper_mass_kg``, ``damper_NAME`` per spread parameter).  Returns the paths written.
        """
        import tomli_w

        from .. import plots

        out = _opt.out_dir(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        outputs, ok = self.outputs(), self.samples["ok"]
        _, exceed = statistics(outputs, ok, self.limits)
        o = self.options
        doc = {
            "format": SUMMARY_FORMAT, "params": o["params"], "effects": o["effects"], "n": self.n, "succeeded": int(np.sum(ok)),
            "failed": len(self.failed), "failures": self.failed[:100], "dispersion": o["dispersion"], "velocity_m_s": o["velocity_m_s"],
            "upper_mass_kg": o["upper_mass_kg"], **({"drop_height_m": o["drop_height_m"]} if o["drop_height_m"] is not None else {}),
            "seed": o["seed"], "devices": self.devices, "processes": self.processes, "rtol": o["rtol"], "wall_time_s": self.wall_time_s,
            "statistics": {k: {s: v for s, v in st.items() if s != "exceedance"} for k, st in self.summary.items()},
            "exceedance": exceed, "sensitivity_dlog_dlog": self.sensitivities, "regression_dlog_dlog": self.regression,
        }
        tmp = out / "summary.toml.tmp"  # written under a temporary name and renamed: never half a summary
        tmp.write_text(tomli_w.dumps(doc))
        os.replace(tmp, out / "summary.toml")
        np.savez(out / "samples.npz", outputs=outputs, ok=ok, velocity_m_s=self.samples["velocity_m_s"],
                 upper_mass_kg=self.samples["upper_mass_kg"], output_names=np.array(OUTPUTS),
                 **{f"damper_{k}": self.samples[k] for k in SPREAD_PARAMS})
        t = envelope_times() if self.envelope is None else self.envelope["t_s"]
        env = (np.zeros((0, 2, len(t))) if self.envelope is None else
               np.stack([self.envelope["main_force_N"], self.envelope["stroke_m"]], axis=1)[ok[: len(self.envelope["stroke_m"])]])
        figures = plots.sweep_figures(outputs[ok], OUTPUTS, env, t, self.sensitivities, out)
        return [out / "summary.toml", out / "samples.npz", *figures]


def sweep(params, n: int, *, velocity=None, mass=MASS_KG, height=None, dispersion: str = "covariance", limits=None, seed: int = 0,
          batch: int = BATCH, rtol: float = RTOL, envelope: int = ENVELOPE_SAMPLES, out_dir=None, resume: bool = False,
          fresh: bool = False, progress=True, process_index=None, process_count=None, wait_s: float = 86400.0) -> Sweep | None:
    """Sample ``n`` dampers and landings, simulate them all, and return their loads' statistics as a :class:`Sweep`.

    Args:
        params: a :class:`~lsdjax.ParameterSet` or the path of a parameter file (lsd-params/1, e.g.
            lsdjax.fit's params.toml); the catalogue effects it carries are swept with it.
        n: the number of samples (at least 2).
        velocity: touchdown velocity range ``(lo, hi)`` [m/s], uniform; default ``(0.5, 3.0)``.
        mass: upper (quarter-vehicle) mass range ``(lo, hi)`` [kg], uniform; ``lo == hi`` fixes it.
        height: drop height range ``(lo, hi)`` [m], uniform, in place of ``velocity``.
        dispersion: ``"covariance"`` (the across-damper spread) or ``"std_error"``.
        limits: ``{output: limit}`` whose exceedance probabilities to report, e.g.
            ``{"force_N": 6000.0}`` (names of :data:`OUTPUTS`' loads or :data:`LIMIT_ALIASES`).
        seed: the random seed (>= 0); the same seed gives the same samples on any hardware.
        batch: the block width, samples per vmapped call on one device (evened out over the blocks).
        rtol: the solver's relative tolerance on the scaled state (atol = rtol / 100), in [1e-10, 1e-3].
        envelope: how many time histories to keep (the first samples'); 0 keeps none.
        out_dir: a folder for the block files (``out_dir/.batches``), so an interrupted sweep can
            resume; ``None`` keeps everything in memory.  Nothing else is written there (see
            :meth:`Sweep.save`).
        resume: continue an interrupted sweep: reuse the block files of an identical one in ``out_dir``.
        fresh: discard the block files of an unfinished sweep in ``out_dir``; without it they are
            refused (a finished sweep's blocks are replaced unasked, and the message says so).
        progress: report progress and messages on stderr.
        process_index, process_count: this process's place among the processes sharing ``out_dir``
            (default ``jax.process_index()``, ``jax.process_count()``); several imply ``resume``.
        wait_s: how long process 0 waits for the other processes' block files [s].

    Returns:
        The :class:`Sweep`; ``None`` in processes other than 0, whose blocks process 0 merges.

    Raises:
        lsdjax.ParameterError: an invalid option, named as ``option=value: reason``, raised
            before any folder is touched or any landing simulated.
        lsdjax.SolverError: every sample failed.
        lsdjax.LsdjaxError: process 0 gave up waiting for another process's blocks.
    """
    return _sweep(**locals(), spelling=_opt.PYTHON_SPELLING)  # first statement: locals() holds the arguments only


def _sweep(params, n, *, velocity, mass, height, dispersion, limits, seed, batch, rtol, envelope, out_dir, resume, fresh, progress,
           process_index, process_count, wait_s, spelling: dict) -> Sweep | None:
    """:func:`sweep`, with its messages and errors naming other options in ``spelling`` (the command line's are flags)."""
    t0 = time.perf_counter()
    # every option is checked before the parameter file is read, a sample drawn or a folder touched
    n = _opt.integer("n", n, 2)
    if height is not None:
        if velocity is not None:
            raise _opt.OptionError("height", height, "give a velocity range or a height range, not both")
        height = _opt.positive_range("height", height)
    else:
        velocity = _opt.positive_range("velocity", VELOCITY_M_S if velocity is None else velocity)
    mass = _opt.positive_range("mass", mass)
    dispersion = _opt.choice("dispersion", dispersion, ("covariance", "std_error"))
    limits = _opt.limits(limits, LIMIT_ALIASES, CONTINUOUS)
    seed = _opt.integer("seed", seed, 0)
    batch = _opt.integer("batch", batch, 1)
    rtol = _opt.number("rtol", rtol, *RTOL_RANGE)
    envelope = _opt.integer("envelope", envelope, 0)
    wait_s = _opt.number("wait_s", wait_s, 0.0)
    out = _opt.out_dir(out_dir)
    if resume and fresh:
        raise _opt.OptionError("fresh", fresh, "cannot be combined with {resume}")
    if resume and out is None:
        raise _opt.OptionError("resume", resume, "needs the {out_dir} that holds the block files")
    if process_index is None or process_count is None:
        import jax

        process_index = jax.process_index() if process_index is None else process_index
        process_count = jax.process_count() if process_count is None else process_count
    nproc = _opt.integer("process_count", process_count, 1)
    proc = _opt.integer("process_index", process_index, 0)
    if proc >= nproc:
        raise _opt.OptionError("process_index", proc, f"must be below the process count {nproc}")
    if nproc > 1 and out is None:
        raise _opt.OptionError("process_count", nproc, "several processes share their blocks through an {out_dir}; give one")
    if nproc > 1 and fresh:
        raise _opt.OptionError("fresh", fresh, "with several processes each would discard the others' blocks; empty the "
                               "folder once before starting them")

    def say(text: str) -> None:
        if progress:
            print(_opt.spell(text, spelling), file=sys.stderr)

    pset = _parameter_set(params)
    base = pset.parameters("mean")
    landing, effects, left_out = landing_of(pset)
    if left_out:
        say(f"lsdjax.sweep: {', '.join(left_out)} from {pset.source} left out: they do not act on one quarter vehicle's loads")
    if height is not None:  # the touchdown velocities of the height range, for the sensitivities' middle condition
        g = float(base.vehicle.gravity_m_s2)
        velocity = (float(np.sqrt(2 * g * height[0])), float(np.sqrt(2 * g * height[1])))
    samples = draw_samples(pset, n, seed, velocity, mass, dispersion, height=height)
    options = {"params": pset.source, "effects": effects, "n": n, "velocity_m_s": list(velocity), "upper_mass_kg": list(mass),
               "drop_height_m": None if height is None else list(height), "dispersion": dispersion, "seed": seed, "batch": batch,
               "rtol": rtol, "envelope": envelope}
    keep = resume or nproc > 1
    bdir = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        bdir = open_batches(out, options, _fingerprint(pset, options), resume=resume, fresh=fresh, process_count=nproc, message=say)
    tty = sys.stderr.isatty()

    def report(done, total, failed):
        if progress:
            line = f"[{time.perf_counter() - t0:6.1f} s] simulated {done}/{total} landings, {failed} failed"
            sys.stderr.write(("\r" + line) if tty else line + "\n")
            sys.stderr.flush()

    result = run_batches(samples, base, batch=batch, out_dir=out, resume=keep, progress=report, rtol=rtol, process_index=proc,
                         process_count=nproc, wait_s=wait_s, landing=landing, envelope_samples=envelope)
    if progress and tty:
        sys.stderr.write("\n")
    if result is None:
        return None
    outputs, ok, env, t_env, n_dev = result
    if bdir is not None:
        finish_batches(bdir)  # every block is in: a later sweep may replace them unasked
    if not np.any(ok):
        raise SolverError(f"every one of the {n} samples failed to integrate; nothing to report"
                          + (f" (their blocks are in {out / '.batches'})" if out is not None else ""))
    stats, _ = statistics(outputs, ok, limits)
    for name in OUTPUTS:
        good = outputs[ok, OUTPUTS.index(name)]
        stats[name]["exceedance"] = {lim: float(np.mean(good > lim)) for key, lim in limits.items() if LIMIT_ALIASES.get(key, key) == name}
    sens = sensitivities(base, float(np.mean(velocity)), float(np.mean(mass)), landing)
    reg = regression_check(samples, outputs, ok)
    outputs = np.where(ok[:, None], outputs, np.nan)  # a failed solve's numbers mean nothing
    named = {**{k: samples.damper[k] for k in SPREAD_PARAMS}, "velocity_m_s": samples.velocity_m_s, "upper_mass_kg": samples.upper_mass_kg,
             "ok": ok, **{k: outputs[:, j] for j, k in enumerate(OUTPUTS)}}
    failed = [{"index": int(i), **samples.row(i)} for i in np.flatnonzero(~ok)]
    kept = None
    if len(env):
        env = np.where(ok[: len(env), None, None], env, np.nan)
        kept = {"t_s": t_env, "main_force_N": env[:, 0, :], "stroke_m": env[:, 1, :]}
    return Sweep(summary=stats, samples=named, failed=failed, sensitivities=sens, regression=reg, envelope=kept, limits=limits,
                 options=options, devices=n_dev, processes=nproc, wall_time_s=time.perf_counter() - t0)


def _parameter_set(params):
    """``params`` as a :class:`~lsdjax.ParameterSet` (read from a file when it is a path)."""
    from ..params import ParameterSet, load_parameter_set

    if isinstance(params, ParameterSet):
        return params
    if not isinstance(params, (str, os.PathLike)):
        raise _opt.OptionError("params", params, "expected a ParameterSet or the path of a parameter file")
    try:
        return load_parameter_set(params)
    except ParameterError as err:
        reason = str(err)
        prefix = f"{Path(params)}: "
        raise _opt.OptionError("params", str(params), reason[len(prefix):] if reason.startswith(prefix) else reason) from None


def _fingerprint(pset, options: dict) -> str:
    """A digest of everything the block files depend on: the parameter values (not the file's
    name), the effects, the samples' options, the block width, the tolerance, lsdjax's version."""
    import tomli_w

    from .. import __version__
    from ..params import parameter_set_to_toml

    blocks_depend_on = {k: v for k, v in options.items() if k != "params"}
    text = json.dumps([__version__, blocks_depend_on], sort_keys=True) + tomli_w.dumps(parameter_set_to_toml(pset))
    return hashlib.sha256(text.encode()).hexdigest()


class _CallableModule(types.ModuleType):
    """The ``lsdjax.sweep`` package, callable as its own :func:`sweep`: ``lsdjax.sweep(params, 100)``
    is ``lsdjax.sweep.sweep(params, 100)``, while ``lsdjax.sweep.Sweep`` and ``python -m
    lsdjax.sweep`` keep working."""

    def __call__(self, *args, **kwargs):
        return sweep(*args, **kwargs)

    __call__.__doc__ = sweep.__doc__
    __call__.__signature__ = inspect.signature(sweep).replace(  # help() and inspect show sweep's own parameters
        parameters=[inspect.Parameter("self", inspect.Parameter.POSITIONAL_ONLY), *inspect.signature(sweep).parameters.values()])


sys.modules[__name__].__class__ = _CallableModule
