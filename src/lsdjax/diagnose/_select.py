"""Fitting and scoring candidate effects: batched fits, held-out prediction, information criterion.

One batched Levenberg-Marquardt fit (:func:`lsdjax.optimize.levenberg_marquardt`)
fits every member at once: the baseline (the paper's model, only the Cd scale free) and one
member per candidate (its parameters and the Cd scale).  Scores:

* ``delta_bic`` - ``chi2_member - chi2_baseline + (k_member - k_baseline) ln N`` on all
  drops (``N`` residual samples, chi-square under the white-noise model estimated from the
  recordings);
* held-out - fit on one drop condition, predict the other (both ways): the member's
  prediction chi-square against the baseline's, as a fraction gained.

* per channel - a candidate that lowers the total by making a channel worse than the
  baseline left it, beyond that channel's noise (:func:`spoiled_channels`), is flagged and
  ranked below every candidate that does not: a physical effect that fixes the forces while
  spoiling kinematics the baseline already fitted is not the explanation.

A candidate is *significant* when ``delta_bic < -BIC_THRESHOLD``, its held-out gain is
positive both ways and it spoils no channel; the best significant candidate wins, otherwise
the answer is "none".
"""

from __future__ import annotations

import dataclasses
import functools
import math
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Optional, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..catalogue import CATALOGUE
from ..data import long_run_covariance, series_covariance
from ..optimize import CHUNK, WORKERS, levenberg_marquardt, map_chunks, stack
from ..solver import succeeded
from . import _problem as P

BIC_THRESHOLD = 50.0  # chi-square units; calibrated on null campaigns (benchmarks/RESULTS.md)
HELDOUT_MIN_GAIN = 0.01  # each way, fraction of the baseline's prediction chi-square
SPOIL_SIGMAS = 5.0  # a channel's chi-square rising by more than this many of its standard deviations, sqrt(2 N) ...
SPOIL_FRACTION = 0.25  # ... and by more than this fraction of the baseline's value is made worse, not noise
PRIOR_WEIGHT = 1.0e-2  # on unconstrained coordinates; the data's curvature is ~1e3-1e6 per unit


@dataclasses.dataclass
class MemberFit:
    label: str
    names: tuple
    k: int
    u: np.ndarray
    theta: np.ndarray  # full parameter vector at the optimum
    chi2: float
    converged: bool
    failed: bool
    iterations: int
    history: np.ndarray

    @classmethod
    def paper(cls, layout: P.Layout) -> "MemberFit":
        """The paper's model on ``layout`` (every candidate neutral, the Cd scale and factors 1), as a fit that was
        not run: the baseline member the stage beyond the catalogue starts from when no catalogue fit is given."""
        return cls("baseline", (), 1, np.zeros(1), layout.neutral(), math.nan, True, False, 0, np.zeros(0))


@functools.lru_cache(maxsize=8)
def _residual_fn(layout: P.Layout):
    def fn(u, a):
        member, data, u0 = a
        r = P.residual(layout, u, member, data)
        return jnp.concatenate([r, PRIOR_WEIGHT * (u - u0)])

    return fn


@functools.lru_cache(maxsize=8)
def _channels_fn(layout: P.Layout):
    def one(u, member, data):
        out, result = P.model_channels(layout, P.full_theta(layout, u, member), data, keys=P.CHANNELS + P.STATE_KEYS)
        return out, result

    return programs.jit(jax.vmap(one, in_axes=(0, 0, None)))


def _batch(tree, b):
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (b,) + jnp.shape(x)), tree)


def members_arrays(layout: P.Layout, members: Sequence[tuple], width: int, starts: Optional[Sequence[dict]] = None):
    rows = [layout.member(m, width, (starts[i] if starts else None)) for i, m in enumerate(members)]
    idx, lo, hi, lg, u0, k = (np.stack([r[j] for r in rows]) for j in range(6))
    return P.Member(jnp.asarray(idx), jnp.asarray(lo), jnp.asarray(hi), jnp.asarray(lg)), u0, k


FIT_TOL = 1.0e-5  # relative: a member is done when an iteration gains, or its linear model promises, less
# ranking tolerance on the gain of an accepted step (the screen, held-out and pair fits): 5e-5 of a chi-square
# of 0.6-1.3e5 (the bundled campaign's members) is 3-7, a tenth of the criterion's threshold, so the last small
# gains it skips cannot change a ranking but would cost iterations.  The promise of the linear model stays at
# FIT_TOL, since at 5e-5 it can stop a member after one rejected step, far above its optimum
# (benchmarks/RESULTS.md, "Notes moved from the code").  The values named come from the polishing fit (FIT_TOL).
RANK_TOL = 5.0e-5


def fit_members(layout: P.Layout, members: Sequence[tuple], data: P.Data, *, width: int, starts=None, max_iterations: int = 12,
                progress: Optional[Callable] = None, checkpoint=None, resume=None, tol: float = FIT_TOL,
                chunk: Optional[int] = CHUNK, workers: int = WORKERS) -> list[MemberFit]:
    """Fit every member (a tuple of candidate names; () is the baseline) together, ``chunk`` members per
    compiled call and ``workers`` calls at once (:data:`CHUNK`, :data:`WORKERS`; ``chunk=None``: all in
    one call); ``tol``: the relative stopping tolerance on an accepted step's gain (:data:`FIT_TOL`, or
    :data:`RANK_TOL` where a fit only ranks; the linear model's promise is always held to :data:`FIT_TOL`).
    ``data``: what every member is fitted to, or a list of it, one per member (all of one shape: the
    drop conditions of a held-out test fitted as one batch)."""
    member, u0, k = members_arrays(layout, members, width, starts)
    b = len(members)
    if isinstance(data, list):
        if len(data) != b:
            raise ValueError(f"fit_members: {len(data)} data for {b} members")
        batched = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *data)
    else:
        batched = _batch(data, b)
    args = (member, batched, jnp.asarray(u0))
    # ftol = tol, ptol = FIT_TOL (1e-5 by default): a member stops when an iteration gains, or the linear model promises,
    # < 1e-5 of its chi-square (~1 for the bundled campaign, far below the significance
    # threshold of 50); steps capped at 1.5 in the
    # unconstrained coordinates, so a wild trial cannot drive a whole batch to the step limit;
    # a member whose steps keep failing (damping above 1e3: steps of ~1e-3 of Gauss-Newton's) is done
    res = levenberg_marquardt(_residual_fn(layout), u0, args, max_iterations=max_iterations, ftol=tol, trials=(1.0, 10.0),
                              max_step=1.5, lam_max=1e3, ptol=FIT_TOL,
                              progress=progress, checkpoint=checkpoint, state=resume, chunk=chunk, workers=workers)
    theta = np.asarray(jax.vmap(lambda u, m: P.full_theta(layout, u, m))(jnp.asarray(res.u), member))
    prior = PRIOR_WEIGHT**2 * np.sum((res.u - u0) ** 2, axis=1)
    out = []
    for i, m in enumerate(members):
        out.append(MemberFit("baseline" if not m else "+".join(m), tuple(m), int(k[i]) - 1, res.u[i], theta[i],
                             float(res.cost[i] - prior[i]), bool(res.converged[i]), bool(res.failed[i]) or not np.isfinite(res.cost[i]),
                             res.iterations, res.history[:, i]))
    return out


def evaluate(layout: P.Layout, rows: Sequence[tuple], data: P.Data, width: int):
    """Model channels of parameter vectors, :data:`CHUNK` per call, :data:`WORKERS` calls at once.

    ``rows``: ``(names, u)`` pairs - a member (tuple of candidate names) and its unconstrained
    vector.  Every call goes through the layout's one compiled batched channel function, whatever
    the number of rows.  Returns ``(models, ok)``: a dict of numpy ``(conditions, legs, n)``
    arrays per row, and whether its integration succeeded.
    """

    if not rows:
        return [], []
    member, _, _ = members_arrays(layout, [names for names, _ in rows], width)
    u = np.stack([np.asarray(u, dtype=np.float64) for _, u in rows])
    arrays = (u, jax.tree_util.tree_map(np.asarray, member))
    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        out, result = map_chunks(_channels_fn(layout), arrays, np.arange(len(rows)), CHUNK, pool,
                                 shared=(data,))
    good = np.asarray(succeeded(result)).reshape(len(rows), -1).all(axis=1)
    models = [{key: v[i] for key, v in out.items()} for i in range(len(rows))]
    return models, [bool(g) for g in good]


def channels(layout: P.Layout, fits: Sequence[MemberFit], data: P.Data, width: int):
    """Model channels of each fit on ``data``, all in one call: see :func:`evaluate`."""
    return evaluate(layout, [(f.names, f.u) for f in fits], data, width)


def chi2_total(models: Sequence[dict], ok: Sequence[bool], records: P.DropRecords) -> np.ndarray:
    """Total chi-square of each model against the records (inf where the integration failed)."""
    return np.asarray([sum(chi2_of(m, records).values()) if o else np.inf for m, o in zip(models, ok)])


def _start_chi2(layout: P.Layout, trials: Sequence[tuple], data: P.Data, records: P.DropRecords, width: int,
                cd_scale: float) -> list:
    """Chi-square of one-parameter members ``(name, value)`` at their starts."""
    rows = [((e,), layout.member((e,), width, {"cd_scale": cd_scale, f"{e}.{CATALOGUE[e].fit[0]}": x})[4]) for e, x in trials]
    return list(chi2_total(*evaluate(layout, rows, data, width), records))


def scan_starts(layout: P.Layout, effects: Sequence[str], data: P.Data, records: P.DropRecords, width: int,
                cd_scale: float, points: int = 5, levels: int = 4, per_side: int = 2) -> dict:
    """Starts of the one-parameter candidates from a batched, refined scan of each one's parameter.

    A one-parameter effect started next to its neutral value can sit where the misfit hardly
    changes (a freeplay gap of 20 um against a 2 mm one), and a sharp effect's misfit is rugged:
    the aux-joint gap's chi-square has a valley about 0.2 mm wide at the true 2.1 mm, and local
    minima 0.01-0.05 mm apart on its walls (spike timing against the sample grid), where
    Levenberg-Marquardt stops (benchmarks/RESULTS.md, "Notes moved from the code").
    :func:`refine_scan` does the search; every candidate's points of one level are
    evaluated together, through the same compiled model as the fits' (:func:`evaluate`).
    Returns ``{name: (value, chi2 at value, chi2 at the start)}`` for each candidate whose
    best value beats its start.
    """
    ranges = {e: CATALOGUE[e].scan_range(CATALOGUE[e].fit[0]) for e in effects if len(CATALOGUE[e].fit) == 1}
    return refine_scan(ranges, lambda trials: _start_chi2(layout, trials, data, records, width, cd_scale),
                       points=points, levels=levels, per_side=per_side)


def refine_scan(ranges: dict, cost: Callable, points: int = 5, levels: int = 4, per_side: int = 2) -> dict:
    """Refined grid search of one parameter per name, all names a level at a time.

    ``ranges``: ``{name: (start, end)}``; ``cost([(name, value), ...]) -> [cost, ...]``.
    Level 1: ``points`` values spaced geometrically (linearly when a range touches zero) from
    the start to the end, and the start itself; then ``levels - 1`` times ``per_side`` values on
    each side of the best so far, between it and its neighbours.  The defaults cost 18
    evaluations per name, the last spacing about 4 % of the value.  Returns
    ``{name: (best value, its cost, the start's cost)}`` for the names whose best beats the start.
    """
    def spaced(a, b, k, ends):
        g = np.geomspace(a, b, k) if a > 0 and b > 0 else np.linspace(a, b, k)
        return g if ends else g[1:-1]

    seen = {e: {} for e in ranges}
    pending = [(e, float(x)) for e, (s0, end) in ranges.items() for x in spaced(s0, end, points + 1, True)]
    for level in range(levels):
        if not pending:
            break
        for (e, x), c in zip(pending, cost(pending)):
            seen[e][x] = c
        pending = []
        if level == levels - 1:
            break
        for e in ranges:
            xs = sorted(seen[e])
            i = int(np.argmin([seen[e][x] for x in xs]))
            for a, b in ((xs[max(i - 1, 0)], xs[i]), (xs[i], xs[min(i + 1, len(xs) - 1)])):  # both sides of the best
                if a != b:
                    pending += [(e, float(x)) for x in spaced(a, b, per_side + 2, False)]
    found = {}
    for e, (s0, _) in ranges.items():
        x = min(seen[e], key=seen[e].get)
        if seen[e][x] < seen[e][float(s0)]:
            found[e] = (x, float(seen[e][x]), float(seen[e][float(s0)]))
    return found


def design_starts(layout: P.Layout, designs: dict, data: P.Data, records: P.DropRecords, width: int, starts: dict) -> dict:
    """The global stage of multi-parameter candidates: every candidate's design points (``designs``:
    ``{name: [{parameter: value}, ...]}``, :meth:`lsdjax.catalogue.Candidate.design`) evaluated with the
    rest of its start (``starts[name]``: the Cd scale, its hinted values), all candidates' points in
    one batched evaluation through the fits' compiled model (:func:`evaluate`).  Returns
    ``{name: (best point, its chi2, the start's chi2)}`` for the candidates whose best point beats
    their start."""
    rows, keys = [], []
    for e, points in designs.items():
        for v in [None] + list(points):
            st = dict(starts[e]) if v is None else {**starts[e], **{f"{e}.{p}": x for p, x in v.items()}}
            rows.append(((e,), layout.member((e,), width, st)[4]))
            keys.append((e, v))
    chi = chi2_total(*evaluate(layout, rows, data, width), records)
    best, start = {}, {}
    for (e, v), c in zip(keys, chi):
        if v is None:
            start[e] = float(c)
        elif np.isfinite(c) and c < best.get(e, (None, np.inf))[1]:
            best[e] = (v, float(c))
    return {e: (v, c, start[e]) for e, (v, c) in best.items() if c < start[e]}


def chi2_of(model: dict, records: P.DropRecords) -> dict:
    """Chi-square per channel of model channels against the records."""
    parts = P.residual_parts(model, records, np)
    return {ch: float(np.sum(r * r)) for ch, r in parts.items()}


def rrms_table(model: dict, records: P.DropRecords) -> dict:
    """Table 6 style RRMS (legs averaged, as the paper's validation) per condition and channel."""
    table = {}
    for i, c in enumerate(records.conditions):
        row = {}
        for ch in P.LEG_CHANNELS:
            w = records.weight[ch][i] > 0
            if not w.any():
                continue
            m = model[ch][i][w].mean(axis=0)
            d = records.measured[ch][i][w].mean(axis=0)
            row[ch] = float(np.sqrt(np.sum((m - d) ** 2) / np.sum(d * d)))
        if records.weight["accel_m_s2"][i] > 0:
            m = model["accel_m_s2"][i].mean(axis=0)
            d = records.measured["accel_m_s2"][i]
            row["accel_m_s2"] = float(np.sqrt(np.sum((m - d) ** 2) / np.sum(d * d)))
        table[c] = row
    return table


@dataclasses.dataclass
class _Linearised:
    """A member's fit linearised at its optimum: the channels at ``u`` and at ``u +- h`` along each of
    its ``kk`` coordinates (``models[0]``, then ``+h, -h`` per coordinate), the residual's Jacobian by
    central differences, ``s2 = SSR / (n - kk)``, ``a_inv = (J^T J)^+`` and the sandwich
    ``a_inv Omega a_inv`` twice: ``Omega`` the Newey-West long-run covariance of the scores over each series
    (:func:`lsdjax.data.long_run_covariance`), and their covariance over whole series
    (:func:`lsdjax.data.series_covariance`: correlation of any length within a record, the records
    independent of one another); :attr:`robust_variance` is the larger of the two per coordinate."""

    models: list
    jac: np.ndarray
    s2: float
    a_inv: np.ndarray
    sandwich: np.ndarray
    sandwich_series: np.ndarray
    h: float
    ok: bool  # every evaluation integrated

    @property
    def robust_variance(self) -> np.ndarray:
        return np.maximum(np.diag(self.sandwich), np.diag(self.sandwich_series))


def _linearised(layout: P.Layout, fit: MemberFit, data: P.Data, records: P.DropRecords, width: int, kk: int,
                h: float = 1e-3) -> _Linearised:
    """:class:`_Linearised` of ``fit`` (its first ``kk`` coordinates), through the compiled channel function."""
    us = [fit.u.copy()]
    for j in range(kk):
        for sgn in (+1, -1):
            u = fit.u.copy()
            u[j] += sgn * h
            us.append(u)
    models, ok = evaluate(layout, [(fit.names, u) for u in us], data, width)
    rows = [_residual_np(m, records) for m in models]
    r0 = rows[0]
    jac = np.stack([(rows[1 + 2 * j] - rows[2 + 2 * j]) / (2 * h) for j in range(kk)], axis=1)
    s2 = float(np.sum(r0 * r0) / max(records.n_residuals - kk, 1))  # the recorded samples only: a missing channel's rows are 0
    a_inv = np.linalg.pinv(jac.T @ jac)
    length = records.measured["accel_m_s2"].shape[-1]  # every part is (..., samples), time last
    scores = (jac * r0[:, None]).reshape(-1, length, kk)
    scores = scores[np.any(scores != 0.0, axis=(1, 2))]  # a series weighted 0 (missing, or another leg's) is none
    bartlett, series = (a_inv @ omega(scores) @ a_inv for omega in (long_run_covariance, series_covariance))
    return _Linearised(models, jac, s2, a_inv, bartlett, series, h, bool(all(ok)))


BASELINE_PROPAGATED_MAX_RELATIVE = 0.5  # a baseline parameter known to worse than this is not propagated (linearisation)


def standard_errors(layout: P.Layout, fit: MemberFit, data: P.Data, records: P.DropRecords, width: int,
                    baseline: Optional[tuple] = None):
    """Standard errors of a member's physical parameters, the Jacobian by central differences (through the
    already-compiled batched channel function).

    The larger, per parameter, of the Gauss-Newton errors scaled by the reduced chi-square and the
    sandwich ``A^-1 Omega A^-1`` (``A = J^T J``, ``Omega`` the Newey-West long-run covariance of the
    scores ``J_t r_t`` over each recorded series, :func:`lsdjax.data.long_run_covariance`): residual
    correlation the whitening did not remove widens them, it never narrows them.

    ``baseline``: ``(params_by_leg, errors, correlations)`` with ``errors`` damper -> {parameter:
    standard error} of the baseline sets the fit holds fixed (an earlier ``lsdjax.fit``'s) and
    ``correlations`` (or None) damper -> ``{"names", "matrix"}``, their correlation within each
    damper.  Their errors are then propagated too: the fitted parameters move with a baseline parameter
    ``b`` by ``du/db = -A^-1 J^T dr/db`` (the implicit-function theorem on the normal equations),
    ``dr/db`` by central differences of one standard error, one damper at a time; the dampers are
    independent (separate tests), a damper's parameters correlated as given, else independent
    (:func:`propagated_variance`).  The discharge coefficient is not propagated (the fit's Cd
    scales re-estimate it), nor a parameter whose error exceeds
    :data:`BASELINE_PROPAGATED_MAX_RELATIVE` of its value.  Returns ``(errors, s2, propagated)`` with
    ``propagated`` the number of baseline parameters carried."""
    member, _, k = members_arrays(layout, [fit.names], width)
    kk = int(k[0])
    lin = _linearised(layout, fit, data, records, width, kk)
    jac, s2, a_inv = lin.jac, lin.s2, lin.a_inv
    var_u = np.maximum(s2 * np.diag(a_inv), lin.robust_variance)
    propagated = 0
    if baseline is not None:
        params_by_leg, errors, correlations = baseline
        cols, labels = _baseline_columns(layout, fit, data, records, width, params_by_leg, errors)
        if cols:
            g = a_inv @ (jac.T @ np.stack(cols, axis=1))  # du per one standard error of each baseline parameter
            var_u = var_u + propagated_variance(g, labels, correlations)
            propagated = len(cols)
    idx = np.asarray(member.idx[0][:kk])
    lo, hi, lg = (np.asarray(x[0][:kk]) for x in (member.lo, member.hi, member.log))
    dtheta = np.asarray(jax.vmap(jax.grad(lambda u, a, b, c: P.to_physical(u, a, b, c)))(jnp.asarray(fit.u[:kk]), lo, hi, lg))
    se = np.abs(dtheta) * np.sqrt(np.maximum(var_u, 0.0))
    return {int(i): float(e) for i, e in zip(idx, se)}, s2, propagated


def _flat_nuisances(table: dict) -> np.ndarray:
    """Every profiled gain and offset of :func:`._problem.nuisance_table` in one vector (channel order)."""
    return np.concatenate([np.ravel(table[ch][k]) for ch in P.CHANNEL_ORDER for k in ("gain", "offset")])


def _unflat_variances(var: np.ndarray, table: dict) -> dict:
    """:func:`_flat_nuisances`'s inverse for a vector of variances: channel -> {"gain": ..., "offset": ...}."""
    out, at = {}, 0
    for ch in P.CHANNEL_ORDER:
        out[ch] = {}
        for k in ("gain", "offset"):
            shape = np.shape(table[ch][k])
            size = int(np.prod(shape))
            out[ch][k] = var[at:at + size].reshape(shape)
            at += size
    return out


def nuisance_errors(layout: P.Layout, fit: MemberFit, data: P.Data, records: P.DropRecords, width: int,
                    params_by_leg: Optional[dict] = None, cd_errors: Optional[dict] = None) -> dict:
    """The marginal standard errors of a member's profiled transducer gains and offsets (addition).

    :func:`lsdjax.nuisance.nuisance_estimates` gives their errors with the physics held fixed. Two
    uncertainties of the physics move them too, and are added to their variances here, to first
    order: the member's fitted parameters ``u`` (``dN/du C_u dN/du^T``, ``C_u`` the Gauss-Newton
    covariance scaled as in :func:`standard_errors`, the Jacobians by central differences through the
    compiled channel function), and each damper's discharge coefficient from the baseline
    (``cd_errors``: damper -> standard error, about ``params_by_leg``, the sets ``data`` holds): a
    damper's coefficient off by its error moves its own leg's forces, which its transducers' gains
    absorb; the member's Cd scale re-fits the part common to the legs (``du = -A^-1 J^T dr``, the implicit-function theorem on the normal equations), and
    the dampers are independent.  Only the coefficient is carried of the baseline's parameters
    (docs/noise.md; benchmarks/RESULTS.md measures the coverage this gives).  Returns channel ->
    ``{"gain_se": ..., "offset_se": ...}`` shaped as :func:`._problem.nuisance_table`'s; the conditional
    errors where a perturbed member fails to integrate."""
    _, _, k = members_arrays(layout, [fit.names], width)
    kk = int(k[0])
    lin = _linearised(layout, fit, data, records, width, kk)
    jac, a_inv = lin.jac, lin.a_inv
    base_table = P.nuisance_table(lin.models[0], records)
    if not lin.ok:  # a perturbed member failed to integrate: no derivatives, the conditional errors stand
        return {ch: {f"{k}_se": np.asarray(base_table[ch][f"{k}_se"], dtype=np.float64) for k in ("gain", "offset")}
                for ch in P.CHANNEL_ORDER}
    flats = [_flat_nuisances(P.nuisance_table(m, records)) for m in lin.models[1:]]  # u + h, u - h per coordinate
    dn_du = np.stack([(flats[2 * j] - flats[2 * j + 1]) / (2 * lin.h) for j in range(kk)], axis=1)
    gn = lin.s2 * a_inv
    widen = np.sqrt(np.maximum(lin.robust_variance / np.maximum(np.diag(gn), 1e-300), 1.0))  # as standard_errors: the largest
    cov_u = gn * np.outer(widen, widen)
    var = np.einsum("ia,ab,ib->i", dn_du, cov_u, dn_du)
    jobs = []
    for d, e in sorted((cd_errors or {}).items() if params_by_leg else ()):
        if d in records.legs and e > 0:
            value = float(params_by_leg[d].damper.discharge_coefficient)
            jobs += [(d, "discharge_coefficient", value + sgn * e) for sgn in (+1.0, -1.0)]
    moved = _with_baseline_changes(layout, fit, data, records, width, params_by_leg, jobs)
    for up, down in zip(moved[0::2], moved[1::2]):
        if up is None or down is None:
            continue
        dr = 0.5 * (_residual_np(up, records) - _residual_np(down, records))
        du = -a_inv @ (jac.T @ dr)
        dn = 0.5 * (_flat_nuisances(P.nuisance_table(up, records)) - _flat_nuisances(P.nuisance_table(down, records)))
        var = var + (dn + dn_du @ du) ** 2
    extra = _unflat_variances(var, base_table)
    out = {}
    for ch in P.CHANNEL_ORDER:
        out[ch] = {f"{k}_se": np.sqrt(np.asarray(base_table[ch][f"{k}_se"], dtype=np.float64) ** 2 + extra[ch][k])
                   for k in ("gain", "offset")}
    return out


def propagated_variance(g: np.ndarray, labels: Sequence[tuple], correlations: Optional[dict] = None) -> np.ndarray:
    """The variance the baseline's errors add to each fitted coordinate: ``diag(G R G^T)`` with ``G`` the
    columns ``g`` (``du`` per one standard error of each baseline parameter ``labels[j] = (damper, name)``)
    and ``R`` block-diagonal over the dampers, each block the damper's correlation from ``correlations``
    (damper -> ``{"names": [...], "matrix": [[...]]}``; a pair it does not name is uncorrelated)."""
    var = np.zeros(g.shape[0])
    for d in dict.fromkeys(dd for dd, _ in labels):
        idx = [j for j, (dd, _) in enumerate(labels) if dd == d]
        r = np.eye(len(idx))
        c = (correlations or {}).get(d)
        if c is not None:
            pos = {n: i for i, n in enumerate(c["names"])}
            here = [a for a, j in enumerate(idx) if labels[j][1] in pos]  # the columns the table names
            there = [pos[labels[idx[a]][1]] for a in here]
            r[np.ix_(here, here)] = np.asarray(c["matrix"], dtype=np.float64)[np.ix_(there, there)]
        gd = g[:, idx]
        var = var + np.maximum(np.einsum("ia,ab,ib->i", gd, r, gd), 0.0)
    return var


def _with_params(data: P.Data, records: P.DropRecords, params_by_leg: dict) -> P.Data:
    """``data`` with the legs' parameters replaced; its records, filters and carries as they are."""
    return eqx.tree_at(lambda x: x.params_legs, data, stack([params_by_leg[leg] for leg in records.legs]))


def _baseline_columns(layout: P.Layout, fit: MemberFit, data: P.Data, records: P.DropRecords, width: int,
                      params_by_leg: dict, errors: dict) -> tuple[list, list]:
    """``(columns, labels)``: ``dr/db`` times one standard error of ``b`` for every propagated baseline
    parameter ``b`` (``labels``: its ``(damper, name)``; see :func:`standard_errors`), by central
    differences through the compiled channel function on ``data`` with the perturbed set,
    :data:`WORKERS` evaluations at once."""
    jobs = []
    for d in records.legs:
        for name, e in sorted((errors or {}).get(d, {}).items()):
            value = float(getattr(params_by_leg[d].damper, name))
            if name != "discharge_coefficient" and 0.0 < e <= BASELINE_PROPAGATED_MAX_RELATIVE * abs(value):
                jobs += [(d, name, value + sign * e) for sign in (+1.0, -1.0)]

    rows = [None if m is None else _residual_np(m, records)
            for m in _with_baseline_changes(layout, fit, data, records, width, params_by_leg, jobs)]
    ok = [i for i in range(0, len(rows), 2) if rows[i] is not None and rows[i + 1] is not None]
    return [0.5 * (rows[i] - rows[i + 1]) for i in ok], [jobs[i][:2] for i in ok]


def _with_baseline_changes(layout: P.Layout, fit: MemberFit, data: P.Data, records: P.DropRecords, width: int,
                           params_by_leg: dict, jobs: Sequence[tuple]) -> list:
    """The member's channels at its optimum with one damper's parameter changed per job ``(damper, name,
    value)``, through the compiled channel function, :data:`WORKERS` evaluations at once; ``None`` where
    a job's integration failed."""
    def one(job):
        d, name, v = job
        legs = dict(params_by_leg)
        legs[d] = params_by_leg[d].replace(**{name: v})
        models, ok = evaluate(layout, [(fit.names, fit.u)], _with_params(data, records, legs), width)
        return models[0] if ok[0] else None

    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        return list(pool.map(one, jobs))


def _residual_np(model: dict, records: P.DropRecords) -> np.ndarray:
    parts = P.residual_parts(model, records, np)
    return np.concatenate([r.ravel() for r in parts.values()])


@dataclasses.dataclass
class Score:
    label: str
    names: tuple
    k: int
    chi2: float
    delta_chi2: float
    delta_bic: float
    heldout_gain: dict  # "1->2": fraction of the baseline's prediction chi-square gained
    significant: bool
    failed: bool
    converged: bool
    values: dict  # "candidate.param": value
    chi2_channels: dict
    negligible: tuple = ()  # the member's candidates fitted at a physically negligible size (never named)
    spoils: tuple = ()  # channels the member makes worse than the baseline left them (never named)


def spoiled_channels(chi2_member: dict, chi2_base: dict, n_channel: dict) -> tuple:
    """The channels whose chi-square ``chi2_member`` raises above ``chi2_base`` by more than both
    :data:`SPOIL_SIGMAS` standard deviations of a chi-square of that channel's ``n_channel`` samples
    and :data:`SPOIL_FRACTION` of the baseline's value (the fraction keeps a channel the baseline
    itself misfits by a model-form difference from flagging small trades).  A candidate contains
    the baseline, so with the right effect every channel can fit at least as well as without it."""
    out = []
    for ch, c in chi2_member.items():
        n = n_channel.get(ch, 0)
        if n <= 0 or ch not in chi2_base:
            continue
        margin = max(SPOIL_SIGMAS * np.sqrt(2.0 * n), SPOIL_FRACTION * chi2_base[ch])
        if c - chi2_base[ch] > margin:
            out.append(ch)
    return tuple(out)


def score(fits: Sequence[MemberFit], n: int, heldout: dict, chi2_channels: Sequence[dict], layout: P.Layout,
          n_channel: Optional[dict] = None) -> list[Score]:
    """Scores of every member against the baseline (``fits[0]``); ranked best first: those that spoil no
    channel (``n_channel``: residual samples per channel; ``None`` checks none) by delta BIC, then
    those that do."""
    base = fits[0]
    out = []
    for i, f in enumerate(fits):
        dchi = f.chi2 - base.chi2
        dbic = dchi + (f.k - base.k) * np.log(n)
        gains = {key: float(v[i]) for key, v in heldout.items()}
        ok = (not f.failed) and np.isfinite(dbic)
        # a candidate contains the paper's model: ending above the baseline means its fit did not converge
        sig = bool(ok and i > 0 and dbic < -BIC_THRESHOLD and gains and all(g > HELDOUT_MIN_GAIN for g in gains.values()))
        vals = {"cd_scale": float(f.theta[0])}
        for j, (cname, p) in enumerate(layout.entries):
            if cname in f.names:
                vals[f"{cname}.{p}"] = float(f.theta[j + 1])
        # an effect at a size that does not matter physically is not named, however much it lowers chi2
        small = tuple(c for c in f.names if CATALOGUE[c].is_negligible({p: vals[f"{c}.{p}"] for p in CATALOGUE[c].fit}))
        worse = spoiled_channels(chi2_channels[i], chi2_channels[0], n_channel) if (n_channel and i > 0 and ok) else ()
        out.append(Score(f.label, f.names, f.k, f.chi2, dchi, float(dbic) if ok else float("inf"), gains,
                         sig and not small and not worse, f.failed, f.converged, vals, chi2_channels[i], small, worse))
    head, rest = out[:1], out[1:]
    rest.sort(key=lambda s: (not np.isfinite(s.delta_bic), bool(s.spoils), s.delta_bic))
    return head + rest


def heldout_chi2(layout, members, records: P.DropRecords, params_by_leg, width, progress=None, starts=None,
                 max_iterations: int = 12, iterations=None, carries=(), with_fits: bool = False):
    """Fit on each condition alone, predict the others: ``{'c1->c2': [per-channel chi-square or None, per member]}``
    (with ``with_fits``, also ``{condition: [MemberFit per member]}``, the fits on each condition alone).

    The fits on every condition are one batch (members x conditions, each condition's records of
    one shape), so its chunks keep the cores busy however few the members.  ``None`` marks a
    member whose prediction failed to integrate.  ``iterations(name) -> (checkpoint, resume)``
    (optional) checkpoints the fit between its iterations (name ``heldout``); ``carries``: the
    layout's quasi-static carries (:func:`._problem.make_data`).  :func:`heldout_gains` turns the
    result into gains against the baseline (``members[0]``)."""
    out = {}
    conds = records.conditions
    if len(conds) < 2:
        return (out, {}) if with_fits else out
    ck, state = iterations("heldout") if iterations else (None, None)
    sub = {c: records.subset([c]) for c in conds}
    on = {c: P.make_data(sub[c], params_by_leg, carries) for c in conds}
    m = len(members)
    fits = fit_members(layout, [x for _ in conds for x in members], [on[c] for c in conds for _ in members], width=width,
                       starts=None if starts is None else [s for _ in conds for s in starts],
                       max_iterations=max_iterations, tol=RANK_TOL,
                       progress=(lambda i, cost: progress("fit on each condition", i, cost)) if progress else None,
                       checkpoint=ck, resume=state)
    for j, c in enumerate(conds):
        for other in conds:
            if other != c:
                model, ok = channels(layout, fits[j * m:(j + 1) * m], on[other], width)
                out[f"c{c}->c{other}"] = [chi2_of(m_, sub[other]) if o else None for m_, o in zip(model, ok)]
    return (out, {c: fits[j * m:(j + 1) * m] for j, c in enumerate(conds)}) if with_fits else out


AT_BOUND_FRACTION = 2.5e-3  # a unit's value this close to a bound (of the range; in logs for a log-scaled one) is left out


def _near_bound(layout: P.Layout, i: int, x: float) -> bool:
    """Whether ``x`` (the full vector's entry ``i``) lies within :data:`AT_BOUND_FRACTION` of the range from a
    bound: there the fit's bounded coordinate flattens, and an error mapped through it is the map's, not the data's."""
    lo, hi, log = layout.bounds(i)
    if log:
        x, lo, hi = math.log(max(x, 1e-300)), math.log(lo), math.log(hi)
    f = (x - lo) / (hi - lo)
    return not AT_BOUND_FRACTION < f < 1.0 - AT_BOUND_FRACTION


def unit_scale_factors(layout, fits_by_condition: dict, records: P.DropRecords, params_by_leg, width, carries=(),
                       max_iterations: int = 12) -> dict:
    """How far one member's fits on independent parts of the campaign disagree, per parameter, against their errors.

    ``fits_by_condition``: condition -> the member's :class:`MemberFit` on that condition's records alone
    (:func:`heldout_chi2` ``with_fits``).  The units are the drops of each (condition, damper): the dampers
    are separate struts with their own transducers, the conditions separate tests.  The member is refitted on
    each unit alone (its stroke and forces; the body acceleration, every leg's together, left out:
    :meth:`._problem.DropRecords.one_leg`, whose records keep the condition's shapes, so the held-out fits'
    programs serve), started from its condition's fit, ``max_iterations`` iterations, one batch.  Where that cannot be (one damper; a
    member that frees a candidate carrying the quasi-static tests along, whose chi-square every damper
    shares) or leaves fewer than three usable units of a parameter, the units are the conditions.  Each
    unit's standard errors are :func:`standard_errors`' on its own records; per parameter (index in
    ``layout``'s full vector), with ``x_k +- s_k`` the values,

        S = sqrt(chi2 / (K - 1)),   chi2 = sum_k (x_k - xbar)^2 / s_k^2,   xbar the weighted mean,

    the scale factor of a set of measurements of one quantity.  ``S`` well above 1 says the errors leave out
    something the units do not share (slow drift the free fall did not show, a model-form difference that
    depends on the drop height or the damper).  A unit whose fit failed, whose error is not finite, or whose
    value lies at a bound (:data:`AT_BOUND_FRACTION`) is left out of that parameter.  Returns ``{index:
    {"units": [(condition, damper or None), ...], "values", "errors", "factor": S, "left_out": [unit, ...]}}``;
    empty where a condition's fit failed or fewer than two conditions remain.
    """
    conds = [c for c, f in fits_by_condition.items() if f is not None and not f.failed]
    if len(conds) < 2:
        return {}
    names = fits_by_condition[conds[0]].names
    subs = {c: records.subset([c]) for c in conds}

    def by_condition():
        units = [((c, None), fits_by_condition[c], subs[c], P.make_data(subs[c], params_by_leg, carries)) for c in conds]
        return _unit_rows(layout, units, width)[0]

    if len(records.legs) < 2 or any(c.candidate in names for c in carries):
        return by_condition()
    keys, recs, starts = [], [], []
    for c in conds:
        for leg in records.legs:
            keys.append((c, leg))
            recs.append(subs[c].one_leg(leg))
            starts.append(layout.starts_of(fits_by_condition[c].theta, names))
    datas = [P.make_data(r, params_by_leg, carries) for r in recs]
    fits = fit_members(layout, [names] * len(keys), datas, width=width, starts=starts, max_iterations=max_iterations,
                       tol=RANK_TOL)
    by_leg, seen = _unit_rows(layout, list(zip(keys, fits, recs, datas)), width)
    rows = {i: row for i, row in by_leg.items() if len(row["units"]) >= 3}
    if seen and all(i in rows for i in seen):
        return rows  # every parameter has three usable leg units: the conditions' errors are not needed
    return {**by_condition(), **rows}


def _unit_rows(layout, units, width) -> tuple[dict, list]:
    """:func:`unit_scale_factors`' rows from ``units``, ``[(key, MemberFit, DropRecords, Data), ...]``, and the
    parameters (indices) the units' errors were computed for."""
    good = [(key, f, standard_errors(layout, f, data, rec, width)[0]) for key, f, rec, data in units if not f.failed]
    params = [int(i) for i in (good[0][2] if good else {})]
    out = {}
    for i in params:
        keep, left = [], []
        for key, f, se in good:
            x, e = float(f.theta[i]), se.get(i, math.nan)
            usable = math.isfinite(x) and math.isfinite(e) and e > 0
            (keep if usable and not _near_bound(layout, i, x) else left).append((key, x, e))
        if len(keep) >= 2:
            x, e = np.asarray([k[1] for k in keep]), np.asarray([k[2] for k in keep])
            out[i] = {"units": [k[0] for k in keep], "values": x.tolist(), "errors": e.tolist(),
                      "factor": scale_factor(x, e), "left_out": [k[0] for k in left]}
    return out, params


def scale_factor(values, errors) -> float:
    """``sqrt(chi2 / (n - 1))`` of ``n >= 2`` measurements ``values +- errors`` of one quantity about their
    weighted mean: about 1 when the errors describe the scatter; for two, ``|x1 - x2| / sqrt(s1^2 + s2^2)``."""
    x, e = np.asarray(values, dtype=float), np.asarray(errors, dtype=float)
    w = 1.0 / e**2
    mean = np.sum(w * x) / np.sum(w)
    return math.sqrt(float(np.sum(w * (x - mean) ** 2)) / (x.size - 1))


def heldout_gains(chi2_by_key: dict) -> tuple[dict, dict]:
    """Gains of every member against the baseline (the first) from :func:`heldout_chi2`'s result.

    Returns ``({'c1->c2': array of the fraction of the baseline's prediction chi-square gained}``,
    ``{'c1->c2': [{channel: fraction gained} per member]})``: -inf / ``{}`` where a prediction
    failed; no per-channel gains for a key whose baseline prediction failed."""
    total, by_channel = {}, {}
    for key, per in chi2_by_key.items():
        chi = np.asarray([sum(x.values()) if x is not None else np.inf for x in per])
        total[key] = (chi[0] - chi) / chi[0]
        if per[0] is not None:
            by_channel[key] = [{ch: (per[0][ch] - x[ch]) / max(per[0][ch], 1e-300) for ch in per[0]} if x is not None else {}
                               for x in per]
    return total, by_channel
