"""One object that ties a model, a parameter set and a solver together (cf. PyBaMM's Simulation).

>>> sim = Simulation(load_parameter_set("configs/paper.toml").parameters("mean"))
>>> drop = sim.drop(0.04)            # dict of numpy arrays at 5 kHz, 0-0.5 s
>>> qs = sim.quasi_static()          # last cycle of the quasi-static test at 30 Hz
>>> headline_numbers(drop)           # touchdown, peaks, rebound, cavitation

Compiled functions are shared by every Simulation with the same model and
save grid (``equinox.filter_jit``), so changing parameters never recompiles.

The one drop path: :func:`drop_solution` integrates the 3-DOF landing of a
:class:`ModelVariant` (the paper's model plus candidate effects, built by name with
:func:`lsdjax.catalogue.build_variant`) or a bare :class:`lsdjax.systems.Landing`;
:func:`drop_channels` adds the sensor model and returns the recorded channels
(differentiable, jit/vmap-able), :func:`simulate_drops` is its numpy wrapper for a
campaign's legs.  :meth:`Simulation.drop`, the catalogue's candidates, the diagnosis and
the sweep's landing program all call them.
"""

from __future__ import annotations

from typing import Any, Mapping, Optional, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import programs
from .errors import SolverError
from .params import Parameters, validate
from .physics.asymmetric_landing import AsymmetricLanding
from .solver import SUCCESSFUL, Solution, SolverConfig, check, solve, succeeded
from .systems import DamperModel, Landing, LocalDamper, QuasiStatic
from .systems.quasi_static import QS_AMPLITUDE_M, QS_CYCLES, QS_SAMPLE_RATE_HZ, QS_SPEED_M_S

QS_SOLVER = SolverConfig(dt0=1e-3, max_steps=100_000)
DROP_CONFIG = SolverConfig(max_steps=6_000)  # a landing from the free-fall start takes ~3.3k steps
CHANNELS = ("stroke_m", "main_force_N", "aux_force_N", "accel_m_s2")  # what a drop test records per leg
LEAD_S = 5.0e-3  # the landing is integrated from this long before the free-fall touchdown


class ModelVariant(eqx.Module):
    """The paper's model plus candidate effects: a landing system, a sensor model, initial tilt.

    ``landing``: the 3-DOF system (its damper and landing effects); ``sensors``: an observation
    model applied to the recorded channels (``None``: ideal sensors); ``asymmetry``: the legs'
    drop-height offsets of a tilted vehicle (``None``: a level landing).
    """

    landing: Landing
    sensors: Optional[eqx.Module] = None  # TransducerDynamics, TransducerResonance or a SensorChain of them
    asymmetry: Optional[AsymmetricLanding] = None


def model_variant(damper_effects: Sequence = (), landing_effects: Sequence = (), sensors: Optional[eqx.Module] = None,
                  asymmetry: Optional[AsymmetricLanding] = None, base_damper: DamperModel = DamperModel(),
                  base_landing_effects: Optional[Sequence] = None) -> ModelVariant:
    """A :class:`ModelVariant`: ``base_damper``'s effects then ``damper_effects`` in the damper (its
    cavitation model kept), ``base_landing_effects`` (default: the paper's, :class:`Landing`'s) then
    ``landing_effects`` in the landing, and the given sensor and tilt models.

    Effects may hold tracers (a diagnosis builds the variant inside jit/vmap when it fits it).
    """
    damper = DamperModel(cavitation=base_damper.cavitation, effects=tuple(base_damper.effects) + tuple(damper_effects))
    base_l = Landing().effects if base_landing_effects is None else tuple(base_landing_effects)
    return ModelVariant(Landing(damper=damper, effects=tuple(base_l) + tuple(landing_effects)), sensors, asymmetry)


def free_fall_start(drop_height_m, gravity_m_s2):
    """Start time, height and speed of the integration: free fall (exact) up to ``LEAD_S`` before touchdown.

    Addition (the paper integrates from the release): before its footpad touches the ground the
    released vehicle falls freely with no strut load, so ``h(t) = h - g t^2 / 2`` is exact there.
    """
    t_td = jnp.sqrt(2.0 * drop_height_m / gravity_m_s2)
    t0 = jnp.maximum(t_td - LEAD_S, 0.0)
    return t0, drop_height_m - 0.5 * gravity_m_s2 * t0 * t0, gravity_m_s2 * t0


def _as_variant(model) -> ModelVariant:
    return model if isinstance(model, ModelVariant) else ModelVariant(model)


def drop_solution(model, params, drop_height_m, leg, ts, *, from_release: bool = False, velocity_m_s=None,
                  config: SolverConfig = DROP_CONFIG, adjoint=None) -> Solution:
    """The 3-DOF landing of one leg, saved at ``ts`` (s from the release): the one drop integration.

    ``model``: a :class:`ModelVariant` or a :class:`Landing`; ``leg`` (1-based, may be a tracer)
    places the leg of a tilted variant (its drop height is ``drop_height_m`` plus the tilt's
    offset), ``None`` for a level model.  At ``t = 0`` the footpad is ``drop_height_m`` above the
    ground, at rest or moving down at ``velocity_m_s`` (m/s).  By default the released vehicle's
    free fall is skipped: the integration starts ``LEAD_S`` before the free-fall touchdown from the
    exact free-fall state (:func:`free_fall_start`; samples before that take the start's values:
    zero stroke and load, ``-g``).  ``from_release``: integrate from ``t = 0`` instead (a force on
    the body in free fall; a landing started at its touchdown speed, ``velocity_m_s``).  ``config``:
    the solver configuration (default :data:`DROP_CONFIG`, the explicit reference with 6k steps);
    ``adjoint``: :func:`lsdjax.solver.adjoint`'s (``None``: checkpointed reverse mode).  Pure: a
    failed solve is reported in the solution's ``result``, never raised.
    """
    variant = _as_variant(model)
    h = drop_height_m
    if variant.asymmetry is not None:
        if leg is None:
            raise ValueError("a tilted model variant (asymmetric_landing) needs the leg's number")
        h = h + variant.asymmetry.height_offsets_m(leg)
    if from_release:
        t0, h0, v0 = jnp.zeros(()), h, (jnp.zeros(()) if velocity_m_s is None else velocity_m_s)
    elif velocity_m_s is not None:
        raise ValueError("velocity_m_s: the free-fall start assumes a release from rest; pass from_release=True")
    else:
        t0, h0, v0 = free_fall_start(h, params.vehicle.gravity_m_s2)
    ts_eff = jnp.maximum(ts, t0)  # samples before the start take its state
    landing = variant.landing
    return solve(landing, params, landing.initial_state(params, h0, v0), t0, ts_eff[-1], ts_eff, config, adjoint=adjoint)


def drop_channels(model, params, drop_height_m, leg, ts, adjoint=None, keys: Sequence[str] = CHANNELS,
                  from_release: bool = False, config: SolverConfig = DROP_CONFIG, velocity_m_s=None):
    """One leg's recorded channels (after the sensor model) for a drop: :func:`drop_solution`'s outputs.

    Returns ``(channels dict, solver result)``: ``keys`` are the system outputs returned, the sensor
    model of a :class:`ModelVariant` acting on the recorded channels among them.  The other arguments are :func:`drop_solution`'s.  Differentiable (through
    ``adjoint``) and jit/vmap-able.
    """
    sol = drop_solution(model, params, drop_height_m, leg, ts, from_release=from_release, velocity_m_s=velocity_m_s,
                        config=config, adjoint=adjoint)
    out = {k: sol.outputs[k] for k in keys}
    sensors = _as_variant(model).sensors
    if sensors is not None:
        out = sensors.observe(ts, out)
    return out, sol.result


@eqx.filter_jit
def _campaign_drops(variant, params_legs, legs, heights, ts, config):
    def one(p, leg, h):
        return drop_channels(variant, p, h, leg, ts, config=config)

    return jax.vmap(one)(params_legs, legs, heights)


def simulate_drops(variant, params_by_leg: Mapping[int, Any], drop_height_m: float, ts,
                   config: SolverConfig = DROP_CONFIG) -> dict[int, dict]:
    """Every leg's :data:`CHANNELS` (numpy) for one drop condition, the legs in one vmapped solve.

    ``variant``: a :class:`ModelVariant` or a :class:`Landing`; ``params_by_leg``: leg number ->
    :class:`Parameters`.  Raises :class:`lsdjax.SolverError` naming the legs whose solve failed.
    """
    legs = sorted(params_by_leg)
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *[params_by_leg[k] for k in legs])
    out, result = _campaign_drops(_as_variant(variant), stacked, jnp.asarray(legs, dtype=jnp.float64),
                                  jnp.full(len(legs), drop_height_m, dtype=jnp.float64), jnp.asarray(ts), config)
    ok = np.asarray(succeeded(result))
    if not ok.all():
        raise SolverError(f"drop from {drop_height_m} m: the solver failed for leg(s) {[l for l, o in zip(legs, ok) if not o]}")
    return {leg: {k: np.asarray(v[i]) for k, v in out.items()} for i, leg in enumerate(legs)}


def _from_release(system, params, drop_height_m, ts, config):
    return drop_solution(system, params, drop_height_m, None, ts, from_release=True, config=config)


_drop_solution = eqx.filter_jit(_from_release)


def _drop_from_release(system, params, drop_height_m, ts, config):
    sol = _from_release(system, params, drop_height_m, ts, config)
    return sol.outputs, succeeded(sol.result), sol.num_steps, sol.num_rejected


# arrays only, so jax.export can keep it on disk (lsdjax.programs): every fit's calibration and validation run it
_drop_arrays = programs.jit(_drop_from_release)


def _drop(system, params, drop_height_m, ts, config) -> Solution:
    """The drop from release as a :class:`~lsdjax.solver.Solution`; a failed solve is run again plainly
    for the solver's own message."""
    outputs, ok, steps, rejected = _drop_arrays(system, params, drop_height_m, ts, config)
    if not bool(ok):
        return _drop_solution(system, params, drop_height_m, ts, config)
    return Solution(jnp.asarray(ts), outputs, SUCCESSFUL, steps, rejected)


@eqx.filter_jit
def _quasi_static(system, params, t1, ts, config, jump_ts):
    return solve(system, params, system.initial_state(params), 0.0, t1, ts, config, jump_ts=jump_ts)


@eqx.filter_jit
def _local(system, params, ts, config):
    return solve(system, params, system.initial_state(params), ts[0], ts[-1], ts, config)


def _numpy(sol) -> dict[str, np.ndarray]:
    out = {k: np.asarray(v) for k, v in sol.outputs.items() if k != "state"}
    out["time_s"] = np.asarray(sol.ts)
    out["num_steps"] = np.asarray(sol.num_steps)
    return out


class Simulation:
    """A model (damper options and landing effects), parameters and a solver configuration.

    ``solver``: the configuration of the drops and the local damper model (default: the
    explicit reference, Tsit5 at rtol 1e-6; :data:`lsdjax.solver.LANDING_SOLVER` is the
    Rosenbrock-W alternative for drops, see :mod:`lsdjax.solver`).
    """

    def __init__(self, params: Parameters, *, damper: DamperModel = DamperModel(), landing: Optional[Landing] = None,
                 solver: SolverConfig = SolverConfig(), name: str = "simulation"):
        validate(params, where=name)
        self.params = params
        self.damper = damper
        self.landing = landing if landing is not None else Landing(damper=damper)
        self.solver = solver
        self.name = name

    def drop(self, drop_height_m: float, t_end_s: float = 0.5, sample_rate_hz: float = 5000.0) -> dict[str, np.ndarray]:
        """The full 3-DOF drop from rest, footpad ``drop_height_m`` above ground."""
        if not drop_height_m > 0:
            raise ValueError(f"{self.name}: drop_height_m must be positive, got {drop_height_m!r}")
        n = int(round(t_end_s * sample_rate_hz)) + 1
        ts = jnp.linspace(0.0, t_end_s, n)
        sol = check(_drop(self.landing, self.params, jnp.asarray(drop_height_m, dtype=jnp.float64), ts, self.solver),
                    f"{self.name}: drop from {drop_height_m} m")
        return _numpy(sol)

    def quasi_static(self, cycles: int = QS_CYCLES, sample_rate_hz: float = QS_SAMPLE_RATE_HZ) -> dict[str, np.ndarray]:
        """The quasi-static test (0 -> 38 mm -> 0 at 0.2 mm/s); the last cycle, time from its start."""
        system = QuasiStatic(model=self.damper)
        period = 2.0 * QS_AMPLITUDE_M / QS_SPEED_M_S
        t1 = cycles * period
        n = int(round(period * sample_rate_hz)) + 1
        ts = jnp.linspace(t1 - period, t1, n)
        sol = check(_quasi_static(system, self.params, t1, ts, QS_SOLVER, jnp.asarray(system.jump_times(cycles))),
                    f"{self.name}: quasi-static test")
        out = _numpy(sol)
        out["time_s"] = out["time_s"] - (t1 - period)
        return out

    def local_damper(self, time_s, stroke_m, velocity_m_s, *, quasi_static: bool = False) -> dict[str, np.ndarray]:
        """The damper driven by a prescribed stroke and velocity (the paper's local damper model)."""
        system = LocalDamper.from_samples(time_s, stroke_m, velocity_m_s, model=self.damper, quasi_static=quasi_static)
        sol = check(_local(system, self.params, jnp.asarray(time_s, dtype=jnp.float64), self.solver), f"{self.name}: local damper")
        return _numpy(sol)


def _first_valley_after(t, f, t0):
    """First local minimum of ``f`` after ``t0`` (the touchdown force valley)."""
    i0 = int(np.searchsorted(t, t0))
    for i in range(max(i0, 1), len(f) - 1):
        if f[i] <= f[i - 1] and f[i] < f[i + 1]:
            return i
    return i0


def headline_numbers(drop: dict[str, np.ndarray]) -> dict[str, float]:
    """The numbers the paper reports for a drop (Figs 9, 11, 13, 14), from simulated outputs."""
    t, yf = drop["time_s"], drop["yf_m"]
    i = int(np.argmax(yf < 0.0))
    t_td = float(t[i - 1] + (t[i] - t[i - 1]) * yf[i - 1] / (yf[i - 1] - yf[i])) if i > 0 else float("nan")
    f, fa, s = drop["main_force_N"], drop["aux_force_N"], drop["stroke_m"]
    iv = _first_valley_after(t, f, t_td)
    ip = int(np.argmin(f))
    im = int(np.argmax(s))
    after = s[im:]
    ir = im + _first_valley_after(np.arange(len(after)), after, 0)
    vap = np.maximum(drop["vapor1_m3"], drop["vapor2_m3"])
    cav = vap > 1e-9
    return {
        "touchdown_time_s": t_td,
        "main_force_touchdown_valley_N": float(f[iv]),
        "main_force_touchdown_valley_time_s": float(t[iv]),
        "main_force_at_0.097s_N": float(np.interp(0.097, t, f)),
        "main_force_peak_N": float(f[ip]),
        "main_force_peak_time_s": float(t[ip]),
        "aux_force_peak_N": float(np.max(fa)),
        "aux_force_min_N": float(np.min(fa)),
        "accel_peak_m_s2": float(np.max(drop["accel_m_s2"])),
        "accel_peak_time_s": float(t[int(np.argmax(drop["accel_m_s2"]))]),
        "max_stroke_m": float(s[im]),
        "max_stroke_time_s": float(t[im]),
        "rebound_m": float(s[im] - s[ir]),
        "cavitation": bool(np.any(cav)),
        "cavitation_start_s": float(t[np.argmax(cav)]) if np.any(cav) else float("nan"),
        "cavitation_end_s": float(t[len(cav) - 1 - np.argmax(cav[::-1])]) if np.any(cav) else float("nan"),
        "max_vapor_volume_m3": float(np.max(vap)),
        "cavitating_chamber": (2 if np.max(drop["vapor2_m3"]) >= np.max(drop["vapor1_m3"]) else 1) if np.any(cav) else 0,
    }
