"""The identification stages: quasi-static, drop (Cd), validation.

Follow one recording: :func:`lsdjax.data.load_dataset` -> stacked stage data
(:mod:`._problems`) -> residuals in unconstrained coordinates (:mod:`._transforms`) ->
batched Levenberg-Marquardt (:mod:`lsdjax.optimize`) -> physical parameters with
Gauss-Newton standard errors -> :mod:`._report`.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..data import Dataset, rrms
from ..params import IDENTIFIED, DamperParams, Parameters
from ..simulation import Simulation
from ..systems import DamperModel
from . import _problems as P
from . import _transforms as T
from ..optimize import covariance_from_jacobian, gauss_newton_covariance, levenberg_marquardt, stack, value_and_jacfwd

# A weak Gaussian prior on the unconstrained coordinates, centred on the start vector:
# its weight is far below the data's curvature for every identifiable parameter (the data
# cost is ~1e-6 at the noise floor, the prior's 1e-8 per unit of u squared), but it stops
# Gauss-Newton from wandering along directions the test does not see (the stick damping
# C_r in a 0.2 mm/s test, where C_r v is ~0.03 N). Standard errors use the data alone.
PRIOR_WEIGHT = 1.0e-4


_STABLE: "collections.OrderedDict" = collections.OrderedDict()
_STABLE_SIZE = 32


def _stable(kind: tuple, make: Callable, *trees):
    """``make()``, or the function an earlier call made for equal ``kind`` and equal ``trees`` (pytrees
    compared by structure and by the bytes of their leaves).

    A stage's residual closes over the fixed parameters and the test machine; made afresh by every
    :func:`lsdjax.identify` call it would be a new function each time, and everything compiled from it
    (the Levenberg-Marquardt step, the covariance, the curves) would be traced and lowered again.
    Equal values give the same function, so a second identification in one process reuses them."""
    leaves, treedef = jax.tree_util.tree_flatten(trees)
    arrays = [np.asarray(x) for x in leaves]
    key = (kind, treedef, tuple((a.dtype.str, a.shape, a.tobytes()) for a in arrays))
    fn = _STABLE.get(key)
    if fn is None:
        fn = _STABLE[key] = make()
        while len(_STABLE) > _STABLE_SIZE:
            _STABLE.popitem(last=False)
    _STABLE.move_to_end(key)
    return fn


@functools.lru_cache(maxsize=32)
def _with_prior(data_residual):
    def residual(u, a):
        u_start = a[-1]
        return jnp.concatenate([data_residual(u, a[:-1]), PRIOR_WEIGHT * (u - u_start)])

    return residual


@functools.lru_cache(maxsize=32)
def _covariance_fn(data_residual, names):
    """The jitted, vmapped Gauss-Newton covariance of ``data_residual`` (one per residual function)."""
    def one(uu, a, n):
        return gauss_newton_covariance(data_residual, uu, a, n, _dlog(uu, names))

    return programs.jit(jax.vmap(one))


def _dlog(uu, names):
    """``d log theta / du`` of each identified parameter at the unconstrained ``uu``."""
    return jnp.stack([jax.grad(lambda x, k=k: jnp.log(T.to_physical(k, x)))(uu[i]) for i, k in enumerate(names)])


def _covariances(data_residual, names, u, args, n_eff):
    """Relative (log) covariance per batch member and the standard errors in physical units."""
    return np.asarray(_covariance_fn(data_residual, tuple(names))(jnp.asarray(u), args, jnp.asarray(n_eff)))


@dataclasses.dataclass
class StageResult:
    """Per damper: fitted parameters, standard errors, RRMS, convergence, loss history."""

    stage: str
    names: tuple
    dampers: list
    params: dict  # damper -> {name: value}
    std_error: dict  # damper -> {name: se}
    rrms: dict  # damper -> {test label: rrms}
    rrms_start: dict  # damper -> {test label: rrms at the start vector}
    converged: dict
    iterations: int
    starts_reaching_best: dict  # damper -> count
    n_starts: int
    history: np.ndarray  # (iterations + 1, dampers) best cost per damper
    skipped: dict  # damper -> reason
    correlation: dict = dataclasses.field(default_factory=dict)  # damper -> {"names": [...], "matrix": [[...]]}
    nuisance: dict = dataclasses.field(default_factory=dict)  # damper -> {"main_force_gain": (value, std error)}




def _best_of_starts(res, n_d, n_s):
    cost = res.cost.reshape(n_d, n_s)
    cost = np.where(np.isfinite(cost), cost, np.inf)
    best = np.argmin(cost, axis=1)
    reach = (cost <= cost[np.arange(n_d), best][:, None] * (1 + 1e-4) + 1e-14).sum(axis=1)
    u = res.u.reshape(n_d, n_s, -1)[np.arange(n_d), best]
    hist = res.history.reshape(res.history.shape[0], n_d, n_s)
    hist = np.where(np.isfinite(hist), hist, np.inf).min(axis=2)
    return u, cost[np.arange(n_d), best], reach, best, hist


def qs_stage(dataset: Dataset, dampers: list[int], base: Parameters, *, starts: int = 1, seed: int = 0,
             progress: Optional[Callable] = None, checkpoint=None, resume=None, model: DamperModel = DamperModel()) -> StageResult:
    """Compressibility and friction parameters of each damper from its quasi-static test (one vmapped problem)."""
    tests = {t.damper: t for t in dataset.quasi_static() if t.damper in dampers}
    skipped = {d: "no quasi-static test in the dataset" for d in dampers if d not in tests}
    fit_d = [d for d in dampers if d in tests]
    names = T.QS_NAMES
    if not fit_d:
        return StageResult("qs", names, dampers, {}, {}, {}, {}, {}, 0, {}, starts, np.zeros((1, 0)), skipped)
    system = P.qs_motion([tests[d] for d in fit_d])
    system = dataclasses.replace(system, model=model)
    data = P.qs_data([tests[d] for d in fit_d], system)
    n_d = len(fit_d)
    u_starts = T.perturbed_starts(names, starts, seed)  # (starts, p)
    u0 = np.tile(u_starts[None], (n_d, 1, 1)).reshape(n_d * starts, -1)
    rep = lambda tree: jax.tree_util.tree_map(lambda x: jnp.repeat(x, starts, axis=0), tree)
    start_d = T.start(names)
    bases = stack([start_d] * (n_d * starts))
    args = (bases, rep(data))

    def make():
        def data_residual(u, a):
            d0, dat = a
            return P.qs_residual(base.replace(damper=T.unpack(u, names, d0)), system, dat)

        return data_residual

    data_residual = _stable(("qs", names), make, base, system)
    args = args + (jnp.asarray(u0),)
    res = levenberg_marquardt(_with_prior(data_residual), u0, args, progress=progress, checkpoint=checkpoint, state=resume)
    u, cost, reach, best, hist = _best_of_starts(res, n_d, starts)
    args_best = (stack([start_d] * n_d), data)
    n_eff = np.asarray(jnp.sum(data.weight, axis=1))
    cov = _covariances(data_residual, names, u, args_best, n_eff)
    out = _collect(names, fit_d, u, cov)
    corr = correlations(names, fit_d, cov)
    u0_best = u0.reshape(n_d, starts, -1)[np.arange(n_d), best]
    cost = cost - PRIOR_WEIGHT**2 * np.sum((u - u0_best) ** 2, axis=1)  # the data part of the optimum's cost
    r0 = np.sqrt(hist[0])
    conv = res.converged.reshape(n_d, starts).any(axis=1) & ~res.failed.reshape(n_d, starts).all(axis=1)
    return StageResult("qs", names, dampers, out[0], out[1],
                       {d: {f"qs-d{d}": float(np.sqrt(c))} for d, c in zip(fit_d, cost)},
                       {d: {f"qs-d{d}": float(x)} for d, x in zip(fit_d, r0)},
                       {d: bool(c) for d, c in zip(fit_d, conv)}, res.iterations,
                       {d: int(k) for d, k in zip(fit_d, reach)}, starts, hist, skipped, corr)


def _collect(names, dampers, u, cov):
    """Physical values and standard errors (``theta * sqrt(var log theta)``) per damper."""
    params, se = {}, {}
    for i, d in enumerate(dampers):
        uu = jnp.asarray(u[i])
        params[d] = {n: float(T.to_physical(n, uu[k])) for k, n in enumerate(names)}
        se[d] = {n: float(params[d][n] * np.sqrt(max(cov[i][k, k], 0.0))) for k, n in enumerate(names)}
    return params, se


def correlations(names, dampers, cov) -> dict:
    """damper -> ``{"names": [...], "matrix": [[...]]}``: the correlation matrix of a stage's parameters
    (of their logarithms, which to first order is that of the parameters), from its covariance ``cov``
    (one per damper); a parameter without a finite positive variance gets a zero row and column."""
    out = {}
    for i, d in enumerate(dampers):
        c = np.asarray(cov[i], dtype=np.float64)
        sd = np.sqrt(np.where(np.isfinite(np.diag(c)) & (np.diag(c) > 0), np.diag(c), np.inf))
        r = np.nan_to_num(c / np.outer(sd, sd), nan=0.0, posinf=0.0, neginf=0.0)
        np.fill_diagonal(r, np.where(np.isfinite(sd), 1.0, 0.0))
        out[d] = {"names": list(names), "matrix": np.clip(r, -1.0, 1.0).tolist()}
    return out


def drop_stage(dataset: Dataset, dampers: list[int], base: Parameters, qs: StageResult, *, window: int = 31, starts: int = 1,
               seed: int = 0, progress=None, checkpoint=None, resume=None, model: DamperModel = DamperModel(),
               gains: bool = False, start: Optional[dict] = None, start_rrms: bool = True) -> StageResult:
    """Each damper's discharge coefficient from every drop condition at once (local damper model).

    ``gains``: profile each leg's main-force transducer gain out of the residual
    (:func:`._problems.main_force_gain`); the coefficient's standard error then carries the gain's
    uncertainty, and ``nuisance[d]["main_force_gain"]`` holds ``(gain, standard error)``.  ``start``: damper ->
    values of the stage's parameters to start that damper's first start from (default the paper's vector).
    ``start_rrms``: also integrate the start vector for ``rrms_start`` (else it is empty)."""
    tests = sorted(dataset.drops(), key=lambda t: t.condition)
    names = T.DROP_NAMES
    if not tests:
        return StageResult("drop", names, dampers, {}, {}, {}, {}, {}, 0, {}, starts, np.zeros((1, 0)), {d: "no drop test" for d in dampers})
    data, available = P.drop_data(tests, dampers, model, window)
    skipped = {d: "no drop test records both its stroke and main-strut force" for d in dampers if not any(available[d].values())}
    # each damper's compressibility/friction: from the quasi-static stage, else the mean of those fitted, else the start vector
    fitted = qs.params
    mean_qs = {n: float(np.mean([fitted[d][n] for d in fitted])) for n in T.QS_NAMES} if fitted else {}
    bases = []
    for d in dampers:
        vals = dict(T.PAPER_START)
        vals.update(mean_qs)
        vals.update(fitted.get(d, {}))
        bases.append(DamperParams(**vals))
    n_d = len(dampers)
    u_starts = T.perturbed_starts(names, starts, seed + 1)
    u0 = np.tile(u_starts[None], (n_d, 1, 1))
    for i, d in enumerate(dampers):
        if start and d in start:
            u0[i, 0] = np.asarray(T.pack(T.start(names, start[d]), names))
    u0 = u0.reshape(n_d * starts, -1)
    rep = lambda tree: jax.tree_util.tree_map(lambda x: jnp.repeat(x, starts, axis=0), tree)
    args = (rep(stack(bases)), rep(data))

    def make():
        def residual(u, a):
            d0, dat = a
            return P.drop_residual(base.replace(damper=T.unpack(u, names, d0)), dat, gain=gains)

        return residual

    residual = _stable(("drop", names, gains), make, base)
    args = args + (jnp.asarray(u0),)
    res = levenberg_marquardt(_with_prior(residual), u0, args, progress=progress, checkpoint=checkpoint, state=resume)
    u, cost, reach, _, hist = _best_of_starts(res, n_d, starts)
    args_best = (stack(bases), data)
    n_eff = np.asarray(jnp.sum(data.weight, axis=(1, 2)))
    at_optimum = _stable(("drop optimum", names, gains), lambda: _drop_optimum_program(base, names, gains), base)
    cov, r_opt, g, var_g = (np.asarray(x) for x in at_optimum(jnp.asarray(u), args_best, jnp.asarray(n_eff)))
    params, se = _collect(names, dampers, u, cov)
    r_opt = r_opt.reshape(n_d, len(tests), -1)
    rr, rr0 = {}, {}
    if start_rrms:
        r_start = np.asarray(_per_condition_fn(residual, len(tests))(jnp.asarray(u_starts[0:1].repeat(n_d, 0)), args_best))
    for i, d in enumerate(dampers):
        rr[d] = {f"drop-c{t.condition}": float(np.sqrt(np.sum(r_opt[i, k] ** 2))) for k, t in enumerate(tests) if available[d][t.condition]}
        if start_rrms:
            rr0[d] = {f"drop-c{t.condition}": float(np.sqrt(np.sum(r_start[i, k] ** 2))) for k, t in enumerate(tests)
                      if available[d][t.condition]}
    nuisance = {}
    if gains:
        nuisance = {d: {"main_force_gain": (float(g[i]), float(np.sqrt(max(var_g[i], 0.0))))} for i, d in enumerate(dampers)}
    for d in skipped:
        params.pop(d, None), se.pop(d, None), nuisance.pop(d, None)
    conv = res.converged.reshape(n_d, starts).any(axis=1) & ~res.failed.reshape(n_d, starts).all(axis=1)
    return StageResult("drop", names, dampers, params, se, rr, rr0, {d: bool(c) for d, c in zip(dampers, conv) if d not in skipped},
                       res.iterations, {d: int(k) for d, k in zip(dampers, reach)}, starts, hist, skipped, nuisance=nuisance)


def _drop_optimum_program(base: Parameters, names: tuple, gains: bool):
    """Per member, everything the drop stage reports at its optimum ``u`` from one forward-mode
    integration, jitted: the covariance of ``log theta`` (:func:`lsdjax.optimize.covariance_from_jacobian`),
    the residual, and with ``gains`` the profiled main-force gain and its variance (else ones and zeros).

    The gain is ``g*(u)``, the closed form of :func:`._problems.main_force_gain` at the model's force;
    its variance is the conditional one (the physics held at ``u``) plus what the physics' own
    uncertainty carries through ``g*``: ``sigma^2 / A + (dg*/dlog theta) C (dg*/dlog theta)^T`` with ``C``
    the covariance of ``log theta`` from the profiled problem.  That sum is the gain's marginal variance
    in the joint linearised problem (the block inverse of its normal equations), ``sigma^2`` estimated as
    in :func:`lsdjax.optimize.gauss_newton_covariance` with the gain counted."""
    def outputs(uu, a):
        d0, dat = a
        m, result = P.drop_model_force(base.replace(damper=T.unpack(uu, names, d0)), dat)
        r = P.drop_residual_of(m, result, dat, gain=gains)
        g, precision = P.main_force_gain(m, dat) if gains else (jnp.ones(()), jnp.ones(()))
        return jnp.concatenate([r, jnp.stack([g, precision])])

    def one(uu, a, n):
        out, jac = value_and_jacfwd(outputs, uu, a)
        r, (g, precision), dlog = out[:-2], out[-2:], _dlog(uu, names)
        cov = covariance_from_jacobian(r, jac[:-2], n, dlog)
        if not gains:
            return cov, r, g, jnp.zeros(())
        dg = jac[-2] / dlog
        ssr = jnp.sum(jnp.where(jnp.isfinite(r), r * r, 0.0))
        sigma2 = ssr / jnp.maximum(n - uu.shape[0] - 1, 1)
        return cov, r, g, sigma2 / precision + dg @ cov @ dg

    return programs.jit(jax.vmap(one))


@functools.lru_cache(maxsize=8)
def _per_condition_fn(residual, n_conditions: int):
    """The drop residuals of each member per condition, jitted (one per residual function)."""
    return programs.jit(jax.vmap(lambda uu, a: residual(uu, a).reshape(n_conditions, -1)))


def combined_correlations(dampers, qs: StageResult, joint: Optional[StageResult] = None) -> dict:
    """damper -> the correlation of its identified parameters (:func:`correlations`): the joint refit's over
    all eight where it ran, else the quasi-static stage's (the drop stage fits one parameter)."""
    out = {}
    for d in dampers:
        for stage in (joint, qs):
            if stage is not None and d in getattr(stage, "correlation", {}):  # a checkpoint of an older version has none
                out[d] = stage.correlation[d]
                break
    return out


def combine(dampers, qs: StageResult, drop: Optional[StageResult], joint: Optional[StageResult] = None):
    """Per-damper identified sets (start vector where a stage could not identify) and the mean/std."""
    sets, se = {}, {}
    for d in dampers:
        vals = dict(T.PAPER_START)
        vals.update(qs.params.get(d, {}))
        errs = dict(qs.std_error.get(d, {}))
        for stage in (drop, joint):
            if stage is not None:
                vals.update(stage.params.get(d, {}))
                errs.update(stage.std_error.get(d, {}))
        sets[d], se[d] = vals, errs
    ident = [d for d in dampers if d in qs.params]
    mean = {}
    for n in IDENTIFIED:
        src = [sets[d][n] for d in dampers if (d in qs.params if n in T.QS_NAMES else (drop is not None and d in drop.params))]
        mean[n] = float(np.mean(src)) if src else T.PAPER_START[n]
    std = {n: float(np.std([sets[d][n] for d in ident], ddof=1)) if len(ident) > 1 else float("nan") for n in IDENTIFIED}
    return sets, se, mean, std


def validate(dataset: Dataset, base: Parameters, mean: dict, model: DamperModel = DamperModel()):
    """The 3-DOF model with the mean set against every drop: Table 6 RRMS per channel (legs averaged).

    Returns ``(table, sims)`` where ``table[condition][channel]`` is an RRMS fraction or a
    reason string when the channel is missing, and ``sims[condition]`` the simulated outputs.
    """
    sim = Simulation(base.replace(damper=DamperParams(**mean)), damper=model, name="validation (mean set)")
    table, sims = {}, {}
    for t in sorted(dataset.drops(), key=lambda t: t.condition):
        n = len(t.time_s)
        out = sim.drop(t.drop_height_m, t_end_s=float(t.time_s[-1]), sample_rate_hz=t.sample_rate_hz)
        sims[t.condition] = out
        row = {}
        def mean_of(ch):
            return np.mean([v for v in ch.values()], axis=0) if ch else None
        meas = {"stroke_m": mean_of(t.stroke_m), "main_force_N": mean_of(t.main_force_N), "aux_force_N": mean_of(t.aux_force_N),
                "accel_m_s2": t.accel_m_s2}
        for ch, m in meas.items():
            if m is None:
                row[ch] = "not recorded"
            else:
                model_ch = np.interp(t.time_s, out["time_s"], out[ch])
                row[ch] = float(rrms(model_ch[:n], m))
        table[t.condition] = row
    return table, sims


def qs_curves(dataset: Dataset, dampers, base: Parameters, sets: dict, model: DamperModel = DamperModel()):
    """Quasi-static model forces at the fitted sets, for overlays: ``{damper: (stroke, measured, model)}``."""
    tests = [t for t in dataset.quasi_static() if t.damper in dampers]
    if not tests:
        return {}
    system = dataclasses.replace(P.qs_motion(tests), model=model)
    data = P.qs_data(tests, system)
    params = stack([DamperParams(**sets[t.damper]) for t in tests])
    make = lambda: programs.jit(jax.vmap(lambda d, ts: P.qs_model_force(base.replace(damper=d), system, ts)[0]))  # noqa: E731
    force = _stable(("qs curves",), make, base, system)(params, data.ts)
    return {t.damper: (t.stroke_m, t.force_N, np.asarray(force[i])[: t.n_samples]) for i, t in enumerate(tests)}


def local_curves(dataset: Dataset, dampers, base: Parameters, sets: dict, window: int = 31, model: DamperModel = DamperModel()):
    """Local damper model forces at the fitted sets: ``{(damper, condition): (t, measured, model)}``."""
    tests = sorted(dataset.drops(), key=lambda t: t.condition)
    if not tests:
        return {}
    data, available = P.drop_data(tests, dampers, model, window)
    params = stack([DamperParams(**sets[d]) for d in dampers])

    def make():
        def per_damper(d, dat):
            return jax.vmap(lambda s, ts, t0: P.local_force(base.replace(damper=d), s, ts, t0)[0])(dat.system, dat.ts, dat.t_start)

        return programs.jit(jax.vmap(per_damper))

    force = np.asarray(_stable(("local curves",), make, base)(params, data))
    out = {}
    for i, d in enumerate(dampers):
        for k, t in enumerate(tests):
            if available[d][t.condition]:
                n = len(t.time_s)
                out[(d, t.condition)] = (t.time_s, t.main_force_N[d], force[i, k, :n])
    return out


def joint_stage(dataset: Dataset, dampers: list[int], base: Parameters, qs: StageResult, drop: StageResult, *, window: int = 31,
                progress=None, checkpoint=None, resume=None, model: DamperModel = DamperModel(), max_iterations: int = 15) -> StageResult:
    """All eight parameters of each damper at once from its quasi-static test and every drop (``--joint``).

    ``max_iterations``: Levenberg-Marquardt iterations (``--joint-iterations``).

    Starts from the two stages' results; the cost is the sum of the quasi-static RRMS^2 and the
    drop RRMS^2 of every condition, so the drops (RRMS ~5 %, dominated by the filtered inputs)
    weigh far more than the quasi-static test (~0.1 %): expect the compressibility parameters
    to move towards what the drops prefer.  Only dampers with both kinds of test take part.
    """
    names = IDENTIFIED
    both = [d for d in dampers if d in qs.params and d in drop.params]
    skipped = {d: "needs both a quasi-static and a drop test" for d in dampers if d not in both}
    if not both:
        return StageResult("joint", names, dampers, {}, {}, {}, {}, {}, 0, {}, 1, np.zeros((1, 0)), skipped)
    qtests = {t.damper: t for t in dataset.quasi_static()}
    system = dataclasses.replace(P.qs_motion([qtests[d] for d in both]), model=model)
    qdata = P.qs_data([qtests[d] for d in both], system)
    ddata, _ = P.drop_data(sorted(dataset.drops(), key=lambda t: t.condition), both, model, window)
    start_sets = [DamperParams(**{**T.PAPER_START, **qs.params[d], **drop.params[d]}) for d in both]
    u0 = np.stack([np.asarray(T.pack(s, names)) for s in start_sets])
    d0 = stack(start_sets)

    def data_residual(u, a):
        dd, qd, dr = a
        p = base.replace(damper=T.unpack(u, names, dd))
        return jnp.concatenate([P.qs_residual(p, system, qd), P.drop_residual(p, dr)])

    args = (d0, qdata, ddata, jnp.asarray(u0))
    # three damping levels per Jacobian: from the two stages' optimum the first Gauss-Newton steps
    # are far too long, and with one level each rejection would cost a whole iteration (benchmarks/RESULTS.md)
    res = levenberg_marquardt(_with_prior(data_residual), u0, args, progress=progress, checkpoint=checkpoint, state=resume,
                              max_iterations=max_iterations, trials=(1.0, 30.0, 1000.0))
    n_eff = np.asarray(jnp.sum(qdata.weight, axis=1) + jnp.sum(ddata.weight, axis=(1, 2)))
    cov = _covariances(data_residual, names, res.u, (d0, qdata, ddata), n_eff)
    params, se = _collect(names, both, res.u, cov)
    corr = correlations(names, both, cov)
    cost = np.sqrt(res.cost)
    return StageResult("joint", names, dampers, params, se, {d: {"joint": float(c)} for d, c in zip(both, cost)},
                       {d: {"joint": float(np.sqrt(res.history[0][i]))} for i, d in enumerate(both)},
                       {d: bool(c) for d, c in zip(both, res.converged)}, res.iterations, {d: 1 for d in both}, 1,
                       res.history, skipped, corr)
