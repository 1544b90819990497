"""Batched least squares, bounded coordinates and chunked mapping: what fit and diagnose share.

The lower layer under :mod:`lsdjax.fit` and :mod:`lsdjax.diagnose` (neither owns it):

* :func:`levenberg_marquardt` - Gauss-Newton with Levenberg-Marquardt damping, the
  Jacobian by forward-mode autodiff through diffrax (``jax.jacfwd``; a handful of
  parameters, thousands of residuals). One jitted, vmapped step per iteration, driven
  from Python so progress can be shown and a run checkpointed between iterations.
* :func:`adam` - first-order alternative: optax's Adam on the summed squared residual,
  gradients by reverse-mode autodiff (used for comparison in benchmarks/).

Both work on a batch (leading axis) of independent problems - dampers, or dampers x
starts, or candidate models - and stop each member on its own criterion.

* :func:`map_chunks` - a jitted function over the active members of a batch, a fixed
  width at a time (one compiled program for any number of members), calls overlapped.
* :func:`to_physical` / :func:`to_unconstrained` - the bounded bijection every fitted
  parameter is optimised through (logistic, or log-logistic for parameters spanning decades),
  so an unconstrained optimiser cannot leave the physical range.
* :func:`stack` - pytrees (records, parameter sets) stacked along a new batch axis.
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, NamedTuple, Optional

from . import _x64  # noqa: F401  (float64)

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import programs


# Batched fits run CHUNK members per compiled call and WORKERS calls at once (threads): one compiled
# program per problem whatever the number of members, a finished member costs nothing, and
# overlapping calls keep several cores busy.  The width is two, not one, because at one XLA compiles
# the batch axis away and the results then differ from the whole batch's by more than rounding
# (benchmarks/RESULTS.md, "Batched fits in chunks" and "Notes moved from the code").
CHUNK = 2
WORKERS = max(1, min(4, os.cpu_count() or 1))


def stack(items):
    """Stack pytrees (records, parameter sets) along a new leading axis."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *items)


def to_physical(u, lo, hi, log):
    """The value in ``(lo, hi)`` of the unconstrained coordinate ``u``.

    ``lo + (hi - lo) sigmoid(u)``, or ``exp(log lo + (log hi - log lo) sigmoid(u))`` where ``log``
    (a Python or a traced boolean: both forms are evaluated and one chosen, so batches may mix them).
    """
    s = jax.nn.sigmoid(u)
    lin = lo + (hi - lo) * s
    lo1, hi1 = jnp.where(log, lo, 1.0), jnp.where(log, hi, 2.0)  # finite logs on the linear branch too
    return jnp.where(log, jnp.exp(jnp.log(lo1) + (jnp.log(hi1) - jnp.log(lo1)) * s), lin)


def to_unconstrained(x, lo, hi, log, margin: float = 1e-9):
    """The inverse of :func:`to_physical`; values at or beyond a bound map to ``margin`` inside it
    (a fraction of the range), so a start on a bound stays finite."""
    x = jnp.asarray(x, dtype=jnp.float64)
    if log:
        x, lo, hi = jnp.log(x), jnp.log(lo), jnp.log(hi)
    f = jnp.clip((x - lo) / (hi - lo), margin, 1 - margin)
    return jnp.log(f) - jnp.log1p(-f)


class FitResult(NamedTuple):
    u: np.ndarray
    cost: np.ndarray
    iterations: int
    converged: np.ndarray
    failed: np.ndarray
    history: np.ndarray  # (iterations + 1, batch) cost


def value_and_jacfwd(fn: Callable, u, args):
    """``fn(u, args)`` and its Jacobian in ``u`` from one forward-mode pass: the pushforwards of
    ``u``'s basis vectors (what :func:`jax.jacfwd` computes), keeping the primal it discards, so a
    caller wanting both integrates the model once, not twice."""
    basis = jnp.eye(jnp.shape(u)[0], dtype=jnp.result_type(u))
    y, jac_t = jax.vmap(lambda t: jax.jvp(lambda x: fn(x, args), (u,), (t,)), out_axes=(None, 0))(basis)
    return y, jac_t.T


@functools.lru_cache(maxsize=32)  # one compiled step per residual function: repeated runs do not recompile
def _make_step(residual: Callable, ftol: float, trials: tuple = (1.0,), max_step: float = float("inf"), lam_max: float = 1e12,
               ptol: float = None):
    """The batched Levenberg-Marquardt iteration, jitted: ``step(u, cost, lam, done, failed, args)``.

    The model is integrated once for the residual and its Jacobian together
    (:func:`value_and_jacfwd`) and once per trial; the trials are independent integrations, which
    XLA's CPU runtime may run at once.  The cost at ``u`` comes from that residual: ``cost`` (the
    previous iteration's accepted trial, ``nan`` before the first) is only passed through for a
    member already done.
    """
    ptol = 100.0 * ftol if ptol is None else ptol
    trial_factors = jnp.asarray(trials, dtype=jnp.float64)

    def cost_of(u, args):
        r = residual(u, args)
        c = jnp.sum(r * r)
        return jnp.where(jnp.isfinite(c), c, jnp.inf)

    def step(u, cost, lam, done, failed, args):
        r, jac = value_and_jacfwd(residual, u, args)
        here = jnp.sum(r * r)
        valid = jnp.isfinite(here)  # a member whose residual is not finite here is failed: never stepped
        here = jnp.where(valid, here, jnp.inf)
        jac = jnp.where(jnp.isfinite(jac), jac, 0.0)
        g = jac.T @ r
        h = jac.T @ jac
        d = jnp.diag(h) + 1e-12 * jnp.max(jnp.diag(h)) + 1e-30
        # one Jacobian, several damping levels tried (``trials`` multiply lambda): a rejected step
        # then costs a cost evaluation instead of a whole iteration with a new Jacobian
        deltas = jax.vmap(lambda m: jnp.linalg.solve(h + lam * m * jnp.diag(d), -g))(trial_factors)
        # a trust region in the unconstrained coordinates: no step longer than ``max_step``
        deltas = deltas * jnp.minimum(1.0, max_step / (jnp.max(jnp.abs(deltas), axis=1, keepdims=True) + 1e-300))
        costs = jnp.stack([cost_of(u + deltas[i], args) for i in range(len(trials))])
        best = jnp.argmin(costs)
        delta, c_new, m_best = deltas[best], costs[best], trial_factors[best]
        u_new = u + delta
        better = valid & (c_new < here)
        predicted = here - jnp.sum((r + jac @ delta) ** 2)  # decrease the linear model promises
        tiny_step = jnp.max(jnp.abs(delta)) <= 1e-7 * (1.0 + jnp.max(jnp.abs(u)))
        # stop when an accepted step gains < ftol, or when the local model promises < 100 ftol (relative):
        # at the noise floor the remaining promise is below the cost's own solver-level roughness
        small = (better & (here - c_new <= ftol * here)) | (predicted <= ptol * here) | tiny_step
        u_out = jnp.where(better & ~done, u_new, u)
        c_out = jnp.where(done, cost, jnp.where(better, c_new, here))
        lam_out = jnp.where(better, lam * m_best / 3.0, lam * trials[-1] * 4.0)
        done_out = done | small | (lam_out > lam_max) | ~valid
        return u_out, c_out, jnp.where(done, lam, lam_out), done_out, failed | ~valid, here

    return programs.jit(jax.vmap(step)), programs.jit(jax.vmap(cost_of))


def map_chunks(fn, arrays, active, width: int, pool=None, shared=()):
    """``fn(*arrays, *shared)`` (jitted; ``arrays`` batched on their leading axis, ``shared`` not) for
    the members ``active`` only, ``width`` at a time: the last call is padded by repeating its last
    member, so every call has one shape and one compiled program serves any number of members.
    The calls run on ``pool`` (a ``concurrent.futures`` executor) when given: XLA's CPU executions
    overlap, so calls at once do more work per second than one (benchmarks/RESULTS.md).
    Returns the outputs of the ``active`` members, in their order, as numpy arrays."""
    active = np.asarray(active)
    groups = [active[k:k + width] for k in range(0, len(active), width)]
    n_batch = len(jax.tree_util.tree_leaves(arrays)[0])

    def call(g):
        whole = len(g) == width == n_batch and np.array_equal(g, np.arange(n_batch))  # nothing to gather
        idx = np.concatenate([g, np.full(width - len(g), g[-1], dtype=g.dtype)])
        sub = arrays if whole else jax.tree_util.tree_map(lambda x: x[idx], arrays)
        out = jax.block_until_ready(fn(*sub, *shared))
        return jax.tree_util.tree_map(lambda x: np.asarray(x)[:len(g)], out)

    outs = list(pool.map(call, groups)) if pool is not None and len(groups) > 1 else [call(g) for g in groups]
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *outs)


def levenberg_marquardt(residual: Callable, u0, args, *, max_iterations: int = 40, ftol: float = 1e-7, trials: tuple = (1.0,),
                        max_step: float = float("inf"), lam_max: float = 1e12, ptol: Optional[float] = None,
                        progress: Optional[Callable[[int, np.ndarray], None]] = None, state: Optional[dict] = None,
                        checkpoint: Optional[Callable[[dict], None]] = None, chunk: Optional[int] = CHUNK,
                        workers: int = WORKERS) -> FitResult:
    """Minimise ``sum residual(u, args)**2`` for each batch member.

    ``residual(u, args) -> (n,)`` for one member; ``u0`` is ``(batch, p)`` and ``args`` a
    pytree batched on its leading axis.  ``state`` resumes from a checkpoint dict written
    by ``checkpoint`` (called after every iteration).  ``trials``: damping multipliers tried
    per iteration with the same Jacobian (the best accepted), for strongly nonlinear problems;
    ``max_step`` caps every step's largest component (a trust region); a member whose damping
    exceeds ``lam_max`` (every step rejected) is done; ``ptol`` (default ``100 ftol``): done when
    the linear model promises less than ``ptol`` of the cost.

    ``chunk`` (:data:`CHUNK`; ``None``: the whole batch in one call): members per compiled call.
    Each iteration steps only the members not yet done, ``chunk`` at a time (the last call
    padded), so a finished member costs nothing and every batch size shares one compiled
    program; ``workers`` (:data:`WORKERS`) such calls run at once, in threads.  The members are
    independent problems, so neither changes a result beyond the last digits, where a call of two
    is vectorised differently from one of the whole batch, and what a stopping rule makes of them
    (benchmarks/RESULTS.md, "Notes moved from the code").
    """
    step, cost_fn = _make_step(residual, ftol, tuple(float(t) for t in trials), float(max_step), float(lam_max),
                               None if ptol is None else float(ptol))
    args = jax.tree_util.tree_map(np.asarray, args)
    b = int(np.shape(u0)[0])
    width = b if chunk is None else max(1, min(int(chunk), b))
    pool = ThreadPoolExecutor(max_workers=int(workers)) if workers > 1 and width < b else None
    everyone = np.arange(b)
    try:
        if state is not None:
            u, cost, lam, done = (np.array(state[k]) for k in ("u", "cost", "lam", "done"))
            it, history = int(state["iteration"]), list(np.asarray(state["history"]))
            failed = np.array(state["failed"]) if "failed" in state else ~np.isfinite(cost)
        else:
            u = np.array(u0, dtype=np.float64)
            cost = np.full(b, np.nan)  # the first step finds each member's cost at its start
            lam = np.full(b, 1e-3, dtype=u.dtype)  # strongly typed, as the step returns it: no second compile
            failed = np.zeros(b, dtype=bool)
            done = np.zeros(b, dtype=bool)
            it, history = 0, []
            if max_iterations <= 0:
                cost = map_chunks(cost_fn, (u, args), everyone, width, pool)
                failed = ~np.isfinite(cost)
                history = [cost.copy()]
        while it < max_iterations and not bool(np.all(done)):
            # without ``chunk`` every member is stepped (a done one is left as it is by the step itself)
            active = everyone if chunk is None else np.flatnonzero(~done)
            *out, here = map_chunks(step, (u, cost, lam, done, failed, args), active, width, pool)
            if not history:  # the first iteration: the starts' costs, from the same integration as the first Jacobian
                history.append(here.copy())
                if progress:
                    progress(0, here.copy())
            for arr, new in zip((u, cost, lam, done, failed), out):
                arr[active] = new
            it += 1
            history.append(cost.copy())
            if progress:
                progress(it, cost.copy())
            if checkpoint:
                checkpoint({"u": u.copy(), "cost": cost.copy(), "lam": lam.copy(), "done": done.copy(),
                            "failed": failed.copy(), "iteration": it, "history": np.asarray(history)})
    finally:
        if pool is not None:
            pool.shutdown()
    return FitResult(u.copy(), cost.copy(), it, done.copy(), failed.copy(), np.asarray(history))


@functools.lru_cache(maxsize=32)
def _value_and_grad(residual: Callable):
    def loss(u, a):
        r = residual(u, a)
        return jnp.sum(r * r)

    return programs.jit(jax.vmap(jax.value_and_grad(loss)))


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
    r, jac = value_and_jacfwd(residual, u, args)
    return covariance_from_jacobian(r, jac, n_effective, dtheta_du)


def covariance_from_jacobian(r, jac, n_effective, dtheta_du):
    """:func:`gauss_newton_covariance` from a residual ``r`` and its Jacobian ``jac`` in ``u`` already
    computed (for a caller that takes more than the covariance from the same integration)."""
    jac = jac / dtheta_du[None, :]
    jac = jnp.where(jnp.isfinite(jac), jac, 0.0)
    h = jac.T @ jac
    w, v = jnp.linalg.eigh(h)
    w = jnp.maximum(w, 1e-14 * jnp.max(w) + 1e-300)
    p = jac.shape[1]
    sigma2 = jnp.sum(r * r) / jnp.maximum(n_effective - p, 1)
    return sigma2 * (v / w) @ v.T
