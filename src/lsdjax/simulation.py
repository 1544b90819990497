"""One object that ties a model, a parameter set and a solver together (cf. PyBaMM's Simulation).

>>> sim = Simulation(load_parameter_set("configs/paper.toml").parameters("mean"))
>>> drop = sim.drop(0.04)            # dict of numpy arrays at 5 kHz, 0-0.5 s
>>> qs = sim.quasi_static()          # last cycle of the quasi-static test at 30 Hz
>>> headline_numbers(drop)           # touchdown, peaks, rebound, cavitation

Compiled functions are shared by every Simulation with the same model and
save grid (``equinox.filter_jit``), so changing parameters never recompiles.
"""

from __future__ import annotations

from typing import Optional

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .params import Parameters, validate
from .solver import SolverConfig, check, solve
from .systems import DamperModel, Landing, LocalDamper, QuasiStatic
from .systems.quasi_static import QS_AMPLITUDE_M, QS_CYCLES, QS_SAMPLE_RATE_HZ, QS_SPEED_M_S

QS_SOLVER = SolverConfig(dt0=1e-3, max_steps=100_000)


@eqx.filter_jit
def _drop(system, params, drop_height_m, ts, config):
    return solve(system, params, system.initial_state(params, drop_height_m), ts[0], ts[-1], ts, config)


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
