"""Least-squares problems: residuals of the model against recordings.

Each residual is ``w * (model - measured) / norm`` with ``norm = sqrt(sum w measured^2)``,
so its squared norm is the square of the paper's RRMS (eq 40, reconstructed in
:func:`lsdjax.data.rrms`); a problem over several tests is the sum of their squared
RRMS (the paper's combined criterion of eq 41 as a least-squares problem).

* :func:`qs_problem` - quasi-static stage: the reduced quasi-static model of one damper
  against its recorded force (tension positive), over the recorded last cycle.
* :func:`drop_problem` - drop stage: the local damper model driven by the Savitzky-Golay
  filtered measured stroke and velocity of one leg, against that leg's main-strut force,
  for every drop condition at once.

Data are stacked across dampers (padded with zero weights where lengths differ), so a
whole stage is one ``jax.vmap`` over dampers.
"""

from __future__ import annotations


import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..errors import LsdjaxError
from ..nuisance import GAIN_BOUNDS
from ..data import DropTest, QuasiStaticTest, savgol_stroke_velocity
from .. import optimize as O
from ..solver import SolverConfig, adjoint, solve, succeeded
from ..systems import LocalDamper, QuasiStatic

QS_CONFIG = SolverConfig(dt0=1e-3, max_steps=20_000)
# Jacobians for Gauss-Newton are taken in forward mode (a few parameters, many residuals);
# reverse mode (for gradient-descent optimisers) uses the solver's checkpointed adjoint.
ADJOINTS = {"forward": adjoint("forward"), "reverse": adjoint("reverse")}
DROP_CONFIG = SolverConfig(max_steps=100_000)  # noisy measured inputs take ~15k steps
QS_CYCLES = 2


class FitError(LsdjaxError):
    """A stage cannot run or converge; the message names the damper and the stage."""


class QSData(eqx.Module):
    ts: jnp.ndarray  # model time of each sample (the recorded cycle is the last of QS_CYCLES)
    force_N: jnp.ndarray  # measured, tension positive
    weight: jnp.ndarray
    norm: jnp.ndarray


class DropData(eqx.Module):
    system: LocalDamper  # batched over conditions
    ts: jnp.ndarray  # (conditions, n)
    t_start: jnp.ndarray  # (conditions,) where the local model starts (just before touchdown)
    force_N: jnp.ndarray  # (conditions, n), measured main-strut force, tension positive
    weight: jnp.ndarray  # (conditions, n)
    norm: jnp.ndarray  # (conditions,)


stack = O.stack  # records and parameter sets stacked along a batch axis


def qs_motion(tests: list[QuasiStaticTest]) -> QuasiStatic:
    """The machine motion shared by the quasi-static tests (nominal speed, amplitude = max stroke)."""
    speeds = {round(t.speed_m_s, 9) for t in tests}
    amps = {round(float(np.max(t.stroke_m)), 4) for t in tests}
    if len(speeds) != 1 or len(amps) != 1:
        raise FitError(f"quasi-static stage: the tests differ in speed {sorted(speeds)} or amplitude {sorted(amps)} m; "
                       "fit them in separate runs")
    return QuasiStatic(speed_m_s=speeds.pop(), amplitude_m=amps.pop())


def qs_data(tests: list[QuasiStaticTest], system: QuasiStatic) -> QSData:
    """Stacked quasi-static data, one row per test (padded with zero weight)."""
    period = 2.0 * system.amplitude_m / system.speed_m_s
    n = max(t.n_samples for t in tests)
    rows = []
    for t in tests:
        if t.duration_s > period * 1.01:
            raise FitError(f"quasi-static stage, damper {t.damper}: the record ({t.duration_s:.1f} s) is longer than one cycle ({period:.1f} s)")
        pad = n - t.n_samples
        ts = (QS_CYCLES - 1) * period + (t.time_s - t.time_s[0])
        ts = np.concatenate([ts, ts[-1] + np.arange(1, pad + 1) * 1e-3])
        f = np.concatenate([t.force_N, np.zeros(pad)])
        w = np.concatenate([np.ones(t.n_samples), np.zeros(pad)])
        rows.append(QSData(jnp.asarray(ts), jnp.asarray(f), jnp.asarray(w), jnp.sqrt(jnp.sum(w * f * f))))
    return stack(rows)


def qs_model_force(params, system: QuasiStatic, ts, mode: str = "forward") -> jnp.ndarray:
    """Model axial force (tension positive) of the quasi-static test at the times ``ts``."""
    t1 = QS_CYCLES * 2.0 * system.amplitude_m / system.speed_m_s
    sol = solve(system, params, system.initial_state(params), 0.0, t1, ts, QS_CONFIG, jump_ts=system.jump_times(QS_CYCLES),
                adjoint=ADJOINTS[mode])
    return -sol.outputs["damper_force_N"], sol.result


def _failed_to_nan(r, result):
    """NaN residuals where the solver failed, so an optimiser rejects the step instead of using garbage."""
    return jnp.where(succeeded(result), r, jnp.nan)


def qs_residual(params, system, data: QSData, mode: str = "forward"):
    force, result = qs_model_force(params, system, data.ts, mode)
    return _failed_to_nan(data.weight * (force - data.force_N) / data.norm, result)


def drop_inputs(test: DropTest, damper: int, window: int):
    """Savitzky-Golay stroke and velocity of one leg (the local model's inputs) and its measured force."""
    if damper not in test.stroke_m:
        return None
    s, v = savgol_stroke_velocity(test.time_s, test.stroke_m[damper], window=window, polyorder=2)
    f = test.main_force_N.get(damper)
    return s, v, f


def drop_data(tests: list[DropTest], dampers: list[int], model, window: int = 31, lead_s: float = 2e-3):
    """Stacked drop data: rows = dampers, columns = conditions (zero weight where a channel is missing).

    The local model runs without end stops: its stroke is prescribed, and measurement
    noise on the stroke at full extension (below zero by ~0.05 mm) would otherwise
    load the stiff top-out stop with kilonewtons that no transducer saw.

    It also starts just before touchdown (:func:`touchdown_time`, less ``lead_s``), at rest
    at atmospheric pressure, and only samples from there on count.  Before touchdown the
    damper hangs at full extension; the filtered stroke noise there is not motion, but
    driven into the model it rings the orifice fluid column and cavitates the 1.8 cm^3 rod
    chamber at 1 atm, which makes the cost rough and its derivative meaningless
    (benchmarks/RESULTS.md, "Notes moved from the code").

    Returns ``(DropData, available)`` with ``available[d][c]`` telling which (damper, condition)
    pairs have both a stroke and a main-force channel.
    """
    n = max(len(t.time_s) for t in tests)
    rows, available = [], {}
    for d in dampers:
        systems, tss, fs, ws, t0s = [], [], [], [], []
        available[d] = {}
        for t in tests:
            inp = drop_inputs(t, d, window)
            ok = inp is not None and inp[2] is not None
            available[d][t.condition] = ok
            time = np.asarray(t.time_s)
            if inp is None:
                s = v = np.zeros_like(time)
            else:
                s, v = inp[0], inp[1]
            f = inp[2] if ok else np.zeros_like(time)
            t0 = max(float(time[0]), touchdown_time(time, s) - lead_s) if inp is not None else float(time[0])
            pad = n - len(time)
            time_p = np.concatenate([time, time[-1] + np.arange(1, pad + 1) / t.sample_rate_hz])
            s = np.concatenate([s, np.full(pad, s[-1])])
            v = np.concatenate([v, np.zeros(pad)])
            w = np.concatenate([np.where(time >= t0, 1.0 if ok else 0.0, 0.0), np.zeros(pad)])
            f = np.concatenate([f, np.zeros(pad)])
            systems.append(LocalDamper.from_samples(time_p, s, v, model=model.without("end_stops")))
            tss.append(jnp.asarray(time_p))
            t0s.append(t0)
            fs.append(jnp.asarray(f))
            ws.append(jnp.asarray(w))
        fs_, ws_ = jnp.stack(fs), jnp.stack(ws)
        norm = jnp.sqrt(jnp.sum(ws_ * fs_ * fs_, axis=-1))
        rows.append(DropData(stack(systems), jnp.stack(tss), jnp.asarray(t0s), fs_, ws_, jnp.where(norm > 0, norm, 1.0)))
    return stack(rows), available


def touchdown_time(time_s, stroke_m, threshold_m: float = 3e-4) -> float:
    """First time the filtered stroke exceeds ``threshold_m`` (6x the default stroke noise)."""
    above = np.flatnonzero(np.asarray(stroke_m) > threshold_m)
    return float(time_s[above[0]]) if above.size else float(time_s[0])


def local_force(params, system: LocalDamper, ts, t_start=None, mode: str = "forward"):
    """Local damper model force (tension positive) at ``ts``, starting at rest at ``t_start``
    (samples before it report the force at ``t_start``)."""
    t0 = ts[0] if t_start is None else t_start
    ts_eff = jnp.maximum(ts, t0)
    sol = solve(system, params, system.initial_state(params), t0, ts_eff[-1], ts_eff, DROP_CONFIG, adjoint=ADJOINTS[mode])
    return -sol.outputs["damper_force_N"], sol.result


def drop_model_force(params, data: DropData, mode: str = "forward"):
    """The local damper model's main-strut force of one damper in every drop condition, ``(conditions, n)``,
    and the solver's result code per condition."""
    return jax.vmap(lambda system, ts, t0: local_force(params, system, ts, t0, mode))(data.system, data.ts, data.t_start)


def main_force_gain(model, data: DropData):
    """The main-force transducer gain that best scales ``model`` onto the recorded force (addition).

    ``measured = gain * true``, one gain per transducer shared by every drop condition it recorded:
    the closed-form least-squares gain of the RRMS-weighted residual ``w (g m - f) / norm`` summed
    over the conditions (variable projection, as :func:`lsdjax.nuisance.profile`), clipped to
    :data:`lsdjax.nuisance.GAIN_BOUNDS`.  The local model's spring comes from the quasi-static stage
    and its damping from the discharge coefficient; a gain scales both, so it is told from the
    coefficient by the quasi-static part of the force (the settled end, the slow strokes).
    Returns ``(gain, precision)`` with ``precision = sum (w m / norm)^2``, the gain's curvature."""
    wm = data.weight * model / data.norm[:, None]
    wf = data.weight * data.force_N / data.norm[:, None]
    den = jnp.sum(wm * wm)
    ok = den > 1e-300
    g = jnp.where(ok, jnp.sum(wm * wf) / jnp.where(ok, den, 1.0), 1.0)
    return jnp.clip(g, *GAIN_BOUNDS), den


def drop_residual_of(model, result, data: DropData, gain: bool = False):
    """:func:`drop_residual` from the model force and result codes of :func:`drop_model_force`."""
    g = main_force_gain(model, data)[0] if gain else 1.0
    r = data.weight * (g * model - data.force_N) / data.norm[:, None]
    return jnp.where(succeeded(result)[:, None], r, jnp.nan).reshape(-1)  # NaN for a condition whose solve failed


def drop_residual(params, data: DropData, mode: str = "forward", gain: bool = False):
    """Residuals of one damper over all its drop conditions, concatenated; with ``gain`` the main-force
    transducer's gain is profiled out (:func:`main_force_gain`)."""
    return drop_residual_of(*drop_model_force(params, data, mode), data, gain)
