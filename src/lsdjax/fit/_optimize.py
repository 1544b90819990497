"""Optimisers for the batched least-squares problems.

* :func:`levenberg_marquardt` - Gauss-Newton with Levenberg-Marquardt damping, the
  Jacobian by forward-mode autodiff through diffrax (``jax.jacfwd``; a handful of
  parameters, thousands of residuals). One jitted, vmapped step per iteration, driven
  from Python so progress can be shown and a run checkpointed between iterations.
* :func:`adam` - first-order alternative: optax's Adam on the summed squared residual,
  gradients by reverse-mode autodiff (used for comparison in benchmarks/).

Both work on a batch (leading axis) of independent problems - dampers, or dampers x
starts - and stop each member on its own criterion.
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple, Optional

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax


class LMState(NamedTuple):
    u: jnp.ndarray  # (batch, p)
    cost: jnp.ndarray  # (batch,) sum of squared residuals
    lam: jnp.ndarray  # (batch,) damping
    done: jnp.ndarray  # (batch,) bool
    failed: jnp.ndarray  # (batch,) bool: non-finite model output


class FitResult(NamedTuple):
    u: np.ndarray
    cost: np.ndarray
    iterations: int
    converged: np.ndarray
    failed: np.ndarray
    history: np.ndarray  # (iterations + 1, batch) cost


@functools.lru_cache(maxsize=32)  # one compiled step per residual function: repeated runs do not recompile
def _make_step(residual: Callable, ftol: float, trials: tuple = (1.0,), max_step: float = float("inf"), lam_max: float = 1e12,
               ptol: float = None):
    ptol = 100.0 * ftol if ptol is None else ptol
    def cost_of(u, args):
        r = residual(u, args)
        c = jnp.sum(r * r)
        return jnp.where(jnp.isfinite(c), c, jnp.inf)

    def step(u, cost, lam, done, failed, args):
        r = residual(u, args)
        jac = jax.jacfwd(residual)(u, args)
        jac = jnp.where(jnp.isfinite(jac), jac, 0.0)
        g = jac.T @ r
        h = jac.T @ jac
        d = jnp.diag(h) + 1e-12 * jnp.max(jnp.diag(h)) + 1e-30
        # one Jacobian, several damping levels tried (``trials`` multiply lambda): a rejected step
        # then costs a cost evaluation instead of a whole iteration with a new Jacobian
        deltas = jnp.stack([jnp.linalg.solve(h + lam * m * jnp.diag(d), -g) for m in trials])
        # a trust region in the unconstrained coordinates: no step longer than ``max_step``
        deltas = deltas * jnp.minimum(1.0, max_step / (jnp.max(jnp.abs(deltas), axis=1, keepdims=True) + 1e-300))
        costs = jnp.stack([cost_of(u + dl, args) for dl in deltas])
        best = jnp.argmin(costs)
        delta, c_new, m_best = deltas[best], costs[best], jnp.asarray(trials)[best]
        u_new = u + delta
        better = c_new < cost
        predicted = cost - jnp.sum((r + jac @ delta) ** 2)  # decrease the linear model promises
        tiny_step = jnp.max(jnp.abs(delta)) <= 1e-7 * (1.0 + jnp.max(jnp.abs(u)))
        # stop when an accepted step gains < ftol, or when the local model promises < 100 ftol (relative):
        # at the noise floor the remaining promise is below the cost's own solver-level roughness
        small = (better & (cost - c_new <= ftol * cost)) | (predicted <= ptol * cost) | tiny_step
        u_out = jnp.where(better & ~done, u_new, u)
        c_out = jnp.where(better & ~done, c_new, cost)
        lam_out = jnp.where(better, lam * m_best / 3.0, lam * trials[-1] * 4.0)
        done_out = done | small | (lam_out > lam_max)
        return u_out, c_out, jnp.where(done, lam, lam_out), done_out, failed | ~jnp.isfinite(cost)

    return jax.jit(jax.vmap(step)), jax.jit(jax.vmap(cost_of))


def levenberg_marquardt(residual: Callable, u0, args, *, max_iterations: int = 40, ftol: float = 1e-7, trials: tuple = (1.0,),
                        max_step: float = float("inf"), lam_max: float = 1e12, ptol: Optional[float] = None,
                        progress: Optional[Callable[[int, np.ndarray], None]] = None, state: Optional[dict] = None,
                        checkpoint: Optional[Callable[[dict], None]] = None) -> FitResult:
    """Minimise ``sum residual(u, args)**2`` for each batch member.

    ``residual(u, args) -> (n,)`` for one member; ``u0`` is ``(batch, p)`` and ``args`` a
    pytree batched on its leading axis.  ``state`` resumes from a checkpoint dict written
    by ``checkpoint`` (called after every iteration).  ``trials``: damping multipliers tried
    per iteration with the same Jacobian (the best accepted), for strongly nonlinear problems;
    ``max_step`` caps every step's largest component (a trust region); a member whose damping
    exceeds ``lam_max`` (every step rejected) is done; ``ptol`` (default ``100 ftol``): done when
    the linear model promises less than ``ptol`` of the cost.
    """
    step, cost_fn = _make_step(residual, ftol, tuple(float(t) for t in trials), float(max_step), float(lam_max),
                               None if ptol is None else float(ptol))
    if state is not None:
        u, cost, lam, done = (jnp.asarray(state[k]) for k in ("u", "cost", "lam", "done"))
        it, history = int(state["iteration"]), list(np.asarray(state["history"]))
        failed = jnp.asarray(state["failed"]) if "failed" in state else ~jnp.isfinite(cost)
    else:
        u = jnp.asarray(u0)
        cost = cost_fn(u, args)
        lam = jnp.full(u.shape[0], 1e-3, dtype=u.dtype)  # strongly typed, as the step returns it: no second compile
        failed = ~jnp.isfinite(cost)
        done = failed
        it, history = 0, [np.asarray(cost)]
        if progress:
            progress(0, np.asarray(cost))
    while it < max_iterations and not bool(jnp.all(done)):
        u, cost, lam, done, failed = step(u, cost, lam, done, failed, args)
        it += 1
        history.append(np.asarray(cost))
        if progress:
            progress(it, np.asarray(cost))
        if checkpoint:
            checkpoint({"u": np.asarray(u), "cost": np.asarray(cost), "lam": np.asarray(lam), "done": np.asarray(done),
                        "failed": np.asarray(failed), "iteration": it, "history": np.asarray(history)})
    return FitResult(np.asarray(u), np.asarray(cost), it, np.asarray(done), np.asarray(failed), np.asarray(history))


@functools.lru_cache(maxsize=32)
def _value_and_grad(residual: Callable):
    def loss(u, a):
        r = residual(u, a)
        return jnp.sum(r * r)

    return jax.jit(jax.vmap(jax.value_and_grad(loss)))


def adam(residual: Callable, u0, args, *, iterations: int = 200, learning_rate: float = 0.05,
         progress: Optional[Callable[[int, np.ndarray], None]] = None) -> FitResult:
    """optax Adam on ``sum residual**2`` per member (reverse-mode gradients through diffrax)."""
    opt = optax.adam(learning_rate)
    vg = _value_and_grad(residual)
    u = jnp.asarray(u0)
    st = jax.vmap(opt.init)(u)
    upd = jax.jit(jax.vmap(lambda g, s, p: opt.update(g, s, p)))
    history = []
    best_u, best_c = u, jnp.full(u.shape[0], jnp.inf)
    for i in range(iterations):
        c, g = vg(u, args)
        history.append(np.asarray(c))
        improved = c < best_c
        best_u = jnp.where(improved[:, None], u, best_u)
        best_c = jnp.where(improved, c, best_c)
        if progress:
            progress(i, np.asarray(c))
        updates, st = upd(g, st, u)
        u = optax.apply_updates(u, updates)
    return FitResult(np.asarray(best_u), np.asarray(best_c), iterations, np.ones(u.shape[0], bool),
                     ~np.isfinite(np.asarray(best_c)), np.asarray(history))


def gauss_newton_covariance(residual: Callable, u, args, n_effective, dtheta_du):
    """Covariance of the physical parameters, relative to their values, from the Gauss-Newton
    (Laplace) approximation at the optimum.

    ``residual`` is the data residual in unconstrained coordinates ``u``; ``dtheta_du`` the
    derivative of each physical parameter ``theta`` with respect to its ``u``, and
    ``theta``'s values are folded in by the caller.  The Jacobian is taken with respect to
    ``log theta`` (``J_u / (dlog theta/du)``), so a parameter pinned near a fit bound keeps
    its true sensitivity.  ``sigma^2 = SSR / (n - p)`` estimates the noise variance from the
    residuals; ``cov = sigma^2 (J^T J)^-1`` with eigenvalues floored at ``1e-14 lambda_max``,
    so an unidentifiable direction gets a huge variance, never a spuriously small one.
    Returns the covariance of ``log theta`` (relative standard errors on its diagonal).
    """
    r = residual(u, args)
    jac = jax.jacfwd(residual)(u, args) / dtheta_du[None, :]
    jac = jnp.where(jnp.isfinite(jac), jac, 0.0)
    h = jac.T @ jac
    w, v = jnp.linalg.eigh(h)
    w = jnp.maximum(w, 1e-14 * jnp.max(w) + 1e-300)
    p = u.shape[0]
    sigma2 = jnp.sum(r * r) / jnp.maximum(n_effective - p, 1)
    return sigma2 * (v / w) @ v.T
