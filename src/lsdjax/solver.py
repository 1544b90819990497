"""The one place that calls diffrax: solvers, tolerances, save grids, adjoints, errors.

Systems are integrated in scaled coordinates ``z = y / scale`` (each system
supplies characteristic magnitudes: MPa for pressures, cm^3 for vapour volumes,
0.1 mm for friction states), so one scalar ``rtol``/``atol`` pair is meaningful
for every state.  States are saved at the save times and the outputs (forces, pressures, ...)
are then computed from them by the system's own ``rates``, vectorised over the
save times with ``jax.vmap`` (faster than ``SaveAt(fn=...)`` inside the loop),
so saved forces are exactly the model's.

Two configurations for the 3-DOF landing:

* :class:`SolverConfig` ``()`` (Tsit5, rtol 1e-6, PI control ``pcoeff = icoeff = 0.3``), the
  default everywhere.  A landing takes about 3.9k steps whatever the tolerance: the 4.2 kg
  footpad's mode on the damper's chamber-1 liquid and the steel aux strut (2-3.5 kHz, lightly
  damped) bounds the explicit step (``benchmarks/step_profile.py``).
* :data:`LANDING_SOLVER` (ROS34PW2, a Rosenbrock-W method of :mod:`lsdjax._rosenbrock`, rtol
  1e-4, integral-only control), opt-in: about 1k steps a landing, main force and stroke within
  6.3e-4 RRMS of a tight solution over the Table 4 dampers and 0.02-0.13 m drops.  Its step
  costs several of Tsit5's (a 14-column Jacobian and a 13x13 factorisation each step), so on a
  CPU it pays for one drop and for ``jax.jacfwd``/``jax.grad`` through it, not in vmapped
  batches, and it compiles slower.  Its control is integral-only because with the PI gains
  above its error estimate accepts wrong landings (benchmarks/RESULTS.md, section "ROS34PW2").

Reverse-mode gradients use ``RecursiveCheckpointAdjoint`` with one checkpoint per
step (``checkpoints = max_steps``): the states are small, and storing every step
avoids recomputation (about half the gradient cost of diffrax's default schedule:
benchmarks/RESULTS.md, "Gradient cost and checkpointing").  Hence the modest default
``max_steps`` (20k; a drop takes about 4k); raise both for long horizons.
"""

from __future__ import annotations

from . import _x64  # noqa: F401  (float64)

from typing import Any, Optional, Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .errors import SolverError
from ._rosenbrock import ROS34PW2

_SOLVERS = {"tsit5": diffrax.Tsit5, "dopri5": diffrax.Dopri5, "dopri8": diffrax.Dopri8, "kvaerno5": diffrax.Kvaerno5, "kvaerno3": diffrax.Kvaerno3,
            "ros34pw2": ROS34PW2}


class SolverConfig(eqx.Module):
    """Solver choice and tolerances (on the scaled state)."""

    solver: str = eqx.field(static=True, default="tsit5")
    rtol: float = eqx.field(static=True, default=1e-6)
    atol: float = eqx.field(static=True, default=1e-8)
    dt0: float = eqx.field(static=True, default=1e-6)
    max_steps: int = eqx.field(static=True, default=20_000)
    checkpoints: Optional[int] = eqx.field(static=True, default=None)  # None: one per step (max_steps)
    pcoeff: float = eqx.field(static=True, default=0.3)
    icoeff: float = eqx.field(static=True, default=0.3)
    dtmax: Optional[float] = eqx.field(static=True, default=None)
    # False: derivatives hold the step sizes fixed (the controller's error norm is not differentiated).  Where
    # the local error is ~0 (an exact free fall) the norm's derivative is unbounded and swamps the sensitivities
    controller_derivative: bool = eqx.field(static=True, default=True)


LANDING_SOLVER = SolverConfig(solver="ros34pw2", rtol=1e-4, atol=1e-6, pcoeff=0.0, icoeff=1.0, max_steps=6_000)


class Solution(eqx.Module):
    """Outputs at the save times, the solver's result code and statistics."""

    ts: jnp.ndarray
    outputs: dict
    result: Any
    num_steps: jnp.ndarray
    num_rejected: jnp.ndarray


def solve(system, params, y0, t0, t1, ts, config: SolverConfig = SolverConfig(), jump_ts: Optional[Sequence[float]] = None, adjoint=None) -> Solution:
    """Integrate ``system`` from ``y0`` at ``t0`` to ``t1``, saving outputs at ``ts``.

    Pure and jit/vmap/grad-able; it never raises on solver failure (``throw=False``):
    call :func:`check` outside of jit to turn a failure into a :class:`SolverError`.
    """
    scale = system.scale(params)
    scale = jax.tree_util.tree_map(lambda a, b: jnp.broadcast_to(jnp.asarray(b, dtype=jnp.float64), jnp.shape(a)), y0, scale)

    def unscale(z):
        return jax.tree_util.tree_map(lambda a, s: a * s, z, scale)

    def field(t, z, args):
        dy, _ = system.rates(t, unscale(z), args)
        return jax.tree_util.tree_map(lambda a, s: a / s, dy, scale)

    z0 = jax.tree_util.tree_map(lambda a, s: a / s, y0, scale)
    norm = optx.rms_norm if config.controller_derivative else (lambda x: jax.lax.stop_gradient(optx.rms_norm(x)))
    controller = diffrax.PIDController(rtol=config.rtol, atol=config.atol, dtmax=config.dtmax, pcoeff=config.pcoeff, icoeff=config.icoeff,
                                       norm=norm)
    if jump_ts is not None:
        controller = diffrax.ClipStepSizeController(controller, jump_ts=jnp.asarray(jump_ts, dtype=jnp.float64))
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field),
        _SOLVERS[config.solver](),
        t0=t0,
        t1=t1,
        dt0=config.dt0,
        y0=z0,
        args=params,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=controller,
        max_steps=config.max_steps,
        adjoint=adjoint if adjoint is not None else diffrax.RecursiveCheckpointAdjoint(checkpoints=config.checkpoints or config.max_steps),
        throw=False,
    )
    ys = unscale(sol.ys)
    outputs = jax.vmap(lambda t, y: system.rates(t, y, params)[1])(jnp.asarray(ts), ys)
    return Solution(jnp.asarray(ts), dict(outputs, state=ys), sol.result, sol.stats["num_steps"], sol.stats["num_rejected_steps"])


def adjoint(mode: str):
    """The differentiation mode of a solve: ``"forward"`` (``jax.jacfwd`` through it, diffrax's
    ``ForwardMode``) or ``"reverse"`` (``None``: :func:`solve`'s checkpointed reverse mode)."""
    if mode == "forward":
        return diffrax.ForwardMode()
    if mode == "reverse":
        return None
    raise ValueError(f"adjoint mode {mode!r}: expected 'forward' or 'reverse'")


SUCCESSFUL = diffrax.RESULTS.successful  # the result code of a solve that succeeded


def succeeded(result) -> jnp.ndarray:
    """Boolean array: where a solve's (possibly batched) result code says it succeeded.

    The one place outside diffrax that reads its result codes; works inside jit.
    """
    return result == SUCCESSFUL


def check(solution: Solution, what: str) -> Solution:
    """Raise :class:`SolverError` naming ``what`` if the solve failed or produced non-finite outputs."""
    ok = np.asarray(succeeded(solution.result))
    if not np.all(ok):
        msg = diffrax.RESULTS[solution.result].replace("\n", " ") if np.ndim(ok) == 0 else "one or more batch members failed"
        raise SolverError(f"{what}: the ODE solver failed after {np.max(np.asarray(solution.num_steps))} steps: {msg}")
    bad = [k for k, v in solution.outputs.items() if k != "state" and not np.all(np.isfinite(np.asarray(v)))]
    if bad:
        raise SolverError(f"{what}: non-finite values in output(s) {', '.join(sorted(bad))}")
    return solution
