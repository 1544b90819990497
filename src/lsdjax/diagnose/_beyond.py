"""Beyond the catalogue: where physics is missing, its form, and the model with it (an addition; not in the paper).

Follow the stage (:func:`discover`):

1. **Columns** (:func:`columns_of`, :func:`forward_pass`).  The best model found (the baseline or the
   catalogue's answer) gets a :class:`lsdjax.physics.discovered_term.DiscoveredTerm` at every
   :data:`~lsdjax.physics.discovered_term.PLACES` entry with all its library terms at coefficient zero
   (the model unchanged).  One forward-mode pass through every drop gives the model's channels and their
   derivative along each coefficient and each physical parameter the best model frees (its
   discharge-coefficient scale, its effect's parameters): one batched problem for every place, as the
   catalogue's screen is for candidates (the places acting in the free fall in a second pass from the
   release).  The whitened, nuisance-profiled residuals are linearised on the host side of that pass
   (:func:`_residual_columns`), for all the drops and for each drop condition alone.
2. **Forms** (:func:`choose`).  At each place, every subset of up to :data:`MAX_TERMS` terms (terms
   indistinguishable on these drops merged first, :func:`_merge`) is fitted by linear least squares
   with the physical parameters free, and the one with the lowest ``chi2 + k ln N`` kept; its linear
   held-out gains are computed (:func:`_heldout`).
3. **Through the full model** (:func:`refine`).  The :data:`REFINE_PLACES` places with the largest linear
   gains are refitted by Gauss-Newton through the model (the same compiled pass), the terms re-chosen at
   each linearisation; each term's confidence is the fraction of block-bootstrap resamples of the
   recorded series that choose it again (:func:`_confidence`), and a term below :data:`STABLE` is dropped
   and the rest refitted.
4. **Held-out test, rank, the answer.**  A form must lower the criterion by more than ``BIC_THRESHOLD``
   and, fitted on one drop condition, predict the other with :data:`HELDOUT_MIN_GAIN` less chi-square
   than the best model refitted on the same condition, both ways.  Places are ranked significant first,
   then by the criterion; every place is reported, even when its form is unclear.  The first refitted
   place is the answer (:class:`Discovery`: a formula with units and errors, the sentence that reads it,
   any rival place the recordings barely tell from it), and a significant one goes into the improved
   model's ``params.toml`` (``[lsdjax.discovered.PLACE]``, :meth:`Discovery.params_table`).
"""

from __future__ import annotations

from .. import _x64  # noqa: F401  (float64)

import dataclasses
import itertools
import math
from typing import Callable, Optional, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..catalogue import CATALOGUE, build_variant
from ..physics.discovered_term import PLACES, discovered_effect
from ..simulation import CHANNELS, DROP_CONFIG, drop_channels
from ..solver import adjoint as solver_adjoint, succeeded
from . import _problem as P
from ._select import BIC_THRESHOLD

MAX_TERMS = 3  # a form a reader can take in: at most this many terms per place
# each way, the fraction of the prediction's chi-square a form must remove: a few-term form at any of seven places is far
# more flexible than one catalogue effect, and on null campaigns the best place's held-out gains reached 1.1 % both
# ways under coloured noise (benchmarks/RESULTS.md, "Beyond the catalogue"); the catalogue's own margin is 1 %
HELDOUT_MIN_GAIN = 0.05
ALIAS_CORRELATION = 0.995  # two terms whose residual columns correlate this closely are one term on these drops
BOOTSTRAP = 200  # block-bootstrap resamples for each term's confidence
# the drops' solver, its step sizes held fixed in the derivatives: the free fall's local error is ~0, where the
# error norm's derivative is unbounded (lsdjax.solver.SolverConfig.controller_derivative)
CONFIG = dataclasses.replace(DROP_CONFIG, controller_derivative=False)
# from the release: the free fall's steps held under the footpad mode's explicit stability limit, where the primal's
# error (~0 in the free fall) would let them grow while the tangents excite that mode
RELEASE_CONFIG = dataclasses.replace(CONFIG, dtmax=1.0e-4, max_steps=8_000)
GN_ITERATIONS = 8  # Gauss-Newton iterations of a place's refit at most (each one forward pass through every drop) ...
GN_TOLERANCE = 1.0e-3  # ... stopped once the subset repeats and an iteration lowers the chi-square by less than this fraction
HALVINGS = 3  # a Gauss-Newton step that raises the chi-square is halved at most this many times


@dataclasses.dataclass(frozen=True)
class Columns:
    """The library's layout: ``free`` the full-vector indices of the best model's physical parameters
    (their names in ``free_names``), then one coefficient per ``(place, term)`` of ``terms``.
    ``from_release``: the drops are integrated from the release (a place whose terms act in the free
    fall, :attr:`lsdjax.physics.discovered_term.Place.free_fall`), else from the free-fall start."""

    layout: object
    free: tuple
    free_names: tuple
    terms: tuple
    from_release: bool = False

    @property
    def size(self) -> int:
        return len(self.free) + len(self.terms)

    @property
    def places(self) -> list[str]:
        return list(dict.fromkeys(p for p, _ in self.terms))

    def of_place(self, place: str) -> list[int]:
        """Indices (in the combined vector) of ``place``'s terms."""
        return [len(self.free) + j for j, (p, _) in enumerate(self.terms) if p == place]

    def start(self, theta) -> np.ndarray:
        """The combined vector at a fit's full ``theta``, every coefficient zero."""
        return np.concatenate([np.asarray(theta)[list(self.free)], np.zeros(len(self.terms))])


def columns_of(layout, fit_names: Sequence[str], places: Sequence[str] = tuple(PLACES)) -> list[Columns]:
    """The combined vectors for a best model freeing ``fit_names`` (catalogue candidates) on ``layout``: one
    for the places whose terms act only in contact (integrated from the free-fall start), one for those
    acting in the free fall too (from the release); an empty group is left out."""
    free = [0] + [layout.index(n, p) for n in fit_names for p in CATALOGUE[n].fit]
    free += list(range(layout.leg_cd_index, layout.leg_cd_index + layout.leg_cd))
    names = (["cd_scale"] + [f"{n}.{p}" for n in fit_names for p in CATALOGUE[n].fit]
             + [f"cd_factor.{k + 2}" for k in range(layout.leg_cd)])
    out = []
    for release in (False, True):
        terms = tuple((pl, t.name) for pl in places if PLACES[pl].free_fall == release for t in PLACES[pl].terms)
        if terms:
            out.append(Columns(layout, tuple(free), tuple(names), terms, release))
    return out


def _effects(cols: Columns, coefs) -> list:
    out = []
    for place in cols.places:
        idx = [j for j, (p, _) in enumerate(cols.terms) if p == place]
        out.append(discovered_effect(place, [cols.terms[j][1] for j in idx], coefs[jnp.asarray(idx)]))
    return out


def _channels(cols: Columns, z, theta0, data: P.Data):
    """Every (condition, leg)'s channels with the combined vector ``z`` (physical parameters, then coefficients)."""
    layout = cols.layout
    theta = theta0.at[jnp.asarray(cols.free)].set(z[:len(cols.free)])
    variant = build_variant(layout.values(theta), discovered=_effects(cols, z[len(cols.free):]))
    scales = P.cd_scales(layout, theta, data.legs.shape[0])
    params_legs = P.carried(layout, theta, data.params_legs, data.carry)
    adjoint = solver_adjoint("forward")
    config = RELEASE_CONFIG if cols.from_release else CONFIG

    def leg(p, leg_no, scale, h):
        p = p.replace(discharge_coefficient=p.damper.discharge_coefficient * scale)
        return drop_channels(variant, p, h, leg_no, data.ts, adjoint=adjoint, keys=CHANNELS + P.STATE_KEYS,
                             from_release=cols.from_release, config=config)

    per_cond = lambda h: jax.vmap(lambda p, l, c: leg(p, l, c, h))(params_legs, data.legs, scales)  # noqa: E731
    out, result = jax.vmap(per_cond)(data.heights_m)
    return out, jnp.all(succeeded(result))


def _pass(cols: Columns):
    """The compiled forward pass: ``(z, theta0, data) -> (channels, d channels / d z, ok)``."""

    def fn(z, theta0, data):
        basis = jnp.eye(z.shape[0], dtype=z.dtype)
        (out, ok), (tan, _) = jax.vmap(lambda t: jax.jvp(lambda x: _channels(cols, x, theta0, data), (z,), (t,)),
                                       out_axes=((None, None), (0, None)))(basis)
        return out, {k: tan[k] for k in CHANNELS}, ok

    return programs.jit(fn)


_PASSES: dict = {}


def forward_pass(cols: Columns, z, theta0, data: P.Data):
    """:func:`_pass` of ``cols`` (one compiled program per layout, the last few kept), as numpy arrays."""
    if cols not in _PASSES:
        if len(_PASSES) >= 2:
            _PASSES.pop(next(iter(_PASSES)))
        _PASSES[cols] = _pass(cols)
    out, tan, ok = _PASSES[cols](jnp.asarray(z), jnp.asarray(theta0), data)
    return {k: np.asarray(v) for k, v in out.items()}, {k: np.asarray(v) for k, v in tan.items()}, bool(ok)


@eqx.filter_jit
def _linearised(model, tangents, rec):
    """The whitened, profiled residuals at ``model`` and their derivative along each tangent (columns last)."""
    fn = lambda m: jnp.concatenate([r.reshape(-1) for r in P.residual_parts(m, rec).values()])  # noqa: E731
    r0 = fn(model)
    jac = jax.vmap(lambda t: jax.jvp(fn, (model,), (t,))[1])(tangents)
    return r0, jac.T


def _residual_columns(model: dict, tangents: dict, records: P.DropRecords, conditions: Optional[Sequence[int]] = None):
    """``(r, J)`` of ``records`` (or of its ``conditions`` alone, their nuisances profiled on them alone)."""
    if conditions is not None:
        idx = [records.conditions.index(c) for c in conditions]
        records = records.subset(conditions)
        model = {k: v[idx] for k, v in model.items()}
        tangents = {k: v[:, idx] for k, v in tangents.items()}
    keys = list(P.CHANNEL_ORDER)
    m = {k: jnp.asarray(model[k]) for k in keys}
    t = {k: jnp.asarray(tangents[k]) for k in keys}
    r, j = _linearised(m, t, _RecordArrays.of(records))
    return np.asarray(r), np.asarray(j)


class _RecordArrays(eqx.Module):
    """What :func:`lsdjax.diagnose._problem.residual_parts` reads of the records, as arrays (a jit argument)."""

    measured: dict
    filters: dict
    weight: dict
    nuisances: object = eqx.field(static=True)

    @classmethod
    def of(cls, records: P.DropRecords) -> "_RecordArrays":
        j = lambda d: {k: jnp.asarray(v) for k, v in d.items()}  # noqa: E731
        return cls(j(records.measured), j(records.filters), j(records.weight), records.nuisances)


# ------------------------------------------------------------------------------------------ the linear forms


def _lstsq(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least squares ``min |a x + b|`` with the columns normalised (zero columns left at 0)."""
    s = np.sqrt(np.sum(a * a, axis=0))
    ok = s > 0
    x = np.zeros(a.shape[1])
    if ok.any():
        x[ok] = np.linalg.lstsq(a[:, ok] / s[ok], -b, rcond=None)[0] / s[ok]
    return x


class _Normal:
    """The normal equations of ``min |r + a x|`` summed per block of residuals (``labels``): the chi-square and
    solution of any subset of columns, for any weighting of the blocks (a bootstrap resample), from small matrices."""

    def __init__(self, r: np.ndarray, a: np.ndarray, labels: np.ndarray):
        s = np.sqrt(np.sum(a * a, axis=0))
        self.scale = np.where(s > 0, s, 1.0)
        an = a / self.scale
        self.blocks = np.unique(labels)
        rows = [labels == b for b in self.blocks]
        self.gram = np.stack([an[w].T @ an[w] for w in rows])
        self.grad = np.stack([an[w].T @ r[w] for w in rows])
        self.rr = np.asarray([float(r[w] @ r[w]) for w in rows])

    def solve(self, cols: Sequence[int], weights: Optional[np.ndarray] = None) -> tuple[float, np.ndarray]:
        w = np.ones(len(self.blocks)) if weights is None else weights
        rr = float(w @ self.rr)
        if not len(cols):
            return rr, np.zeros(0)
        ix = np.asarray(cols)
        g = np.tensordot(w, self.grad, 1)[ix]
        gm = np.tensordot(w, self.gram, 1)[np.ix_(ix, ix)]
        x = -np.linalg.lstsq(gm, g, rcond=1e-12)[0]
        return rr + float(g @ x), x / self.scale[ix]


def _merge(j: np.ndarray, free: Sequence[int], place_cols: Sequence[int], names: Sequence[str]) -> tuple[list, dict]:
    """The place's columns with those indistinguishable on these drops merged: after the physical parameters'
    columns are projected out, a column correlating above :data:`ALIAS_CORRELATION` with an earlier one (the
    library lists simpler forms first) is dropped, and named as that one's alias.  A column that vanishes
    (the place's term does nothing on these drops) is dropped too."""
    a = j[:, list(free)]
    q = np.linalg.qr(a / np.maximum(np.sqrt(np.sum(a * a, axis=0)), 1e-300))[0] if a.shape[1] else np.zeros((j.shape[0], 0))
    kept, aliases, unit = [], {}, {}
    for c, name in zip(place_cols, names):
        v = j[:, c] - q @ (q.T @ j[:, c])
        nv = float(np.linalg.norm(v))
        if nv <= 1e-9 * max(float(np.linalg.norm(j[:, c])), 1e-300):
            continue
        v = v / nv
        twin = next((k for k in kept if abs(float(unit[k] @ v)) > ALIAS_CORRELATION), None)
        if twin is None:
            kept.append(c)
            unit[c] = v
        else:
            aliases.setdefault(twin, []).append(name)
    return kept, aliases


@dataclasses.dataclass
class PlaceForm:
    """One place's form: its terms, coefficients (physical units), chi-square change against the best model,
    criterion ``delta_chi2 + k ln N``, merged aliases, each term's bootstrap confidence, the held-out gains,
    and ``refined``: fitted through the full model (Gauss-Newton with the terms re-chosen at each
    linearisation), not only linearised at zero."""

    place: str
    terms: list
    coefficients: list
    delta_chi2: float
    delta_bic: float
    aliases: dict
    confidence: dict
    heldout: dict = dataclasses.field(default_factory=dict)
    refined: bool = False

    @property
    def reproducible(self) -> bool:
        return bool(self.heldout) and all(g > HELDOUT_MIN_GAIN for g in self.heldout.values())

    @property
    def significant(self) -> bool:
        return bool(self.terms) and self.delta_bic < -BIC_THRESHOLD and (self.reproducible or not self.heldout)



@dataclasses.dataclass
class _Choice:
    sub: tuple  # combined-vector indices of the chosen terms
    chi2: float  # of the linear model with them
    chi2_free: float  # with the physical parameters alone
    step: np.ndarray  # the solution: physical parameters' increments, then the terms' coefficients
    aliases: dict
    kept: list


def _place_columns(j: np.ndarray, cols: Columns, place: str, allowed: Optional[Sequence[int]] = None) -> tuple[list, dict]:
    """``place``'s columns (only those ``allowed``, when given), indistinguishable ones merged (:func:`_merge`)."""
    place_cols = [c for c in cols.of_place(place) if allowed is None or c in allowed]
    return _merge(j, range(len(cols.free)), place_cols, [cols.terms[c - len(cols.free)][1] for c in place_cols])


def _best_subset(normal: _Normal, nf: int, n_terms: int, n_pen: float, w: Optional[np.ndarray] = None) -> tuple:
    """The subset (positions among the ``n_terms`` term columns after the ``nf`` physical ones of ``normal``) of at
    most :data:`MAX_TERMS` terms with the lowest ``chi2 + k ln(n_pen)``, the blocks weighted by ``w``: its positions,
    chi-square and solution, and the chi-square with the physical parameters alone."""
    pen = math.log(max(n_pen, 2.0))
    chi_free, x_free = normal.solve(list(range(nf)), w)
    best = ((), chi_free, x_free)
    for k in range(1, min(MAX_TERMS, n_terms) + 1):
        for sub in itertools.combinations(range(n_terms), k):
            c2, x = normal.solve(list(range(nf)) + [nf + i for i in sub], w)
            if c2 + k * pen < best[1] + len(best[0]) * pen:
                best = (sub, c2, x)
    return best + (chi_free,)


def choose(r: np.ndarray, j: np.ndarray, cols: Columns, place: str, n_pen: float,
           allowed: Optional[Sequence[int]] = None) -> _Choice:
    """The subset of ``place``'s terms (at most :data:`MAX_TERMS`, indistinguishable ones merged first; only the
    combined-vector indices ``allowed`` when given) with the lowest ``chi2 + k ln(n_pen)`` of the linear model
    ``r + J x``, the physical parameters free with every subset."""
    nf = len(cols.free)
    kept, aliases = _place_columns(j, cols, place, allowed)
    normal = _Normal(r, j[:, list(range(nf)) + kept], np.zeros(len(r), dtype=int))
    sub, c2, x, chi_free = _best_subset(normal, nf, len(kept), n_pen)
    return _Choice(tuple(kept[i] for i in sub), c2, chi_free, x, aliases, kept)


def _confidence(r, j, cols, place, n_pen, labels, rng, sub) -> dict:
    """Each chosen term's block-bootstrap confidence: the fraction of :data:`BOOTSTRAP` resamples of the residuals'
    series (with replacement) whose own choice contains it."""
    nf = len(cols.free)
    kept, _ = _place_columns(j, cols, place)
    normal = _Normal(r, j[:, list(range(nf)) + kept], labels)
    hits = {c: 0 for c in sub}
    nb = len(normal.blocks)
    for _ in range(BOOTSTRAP):
        w = np.bincount(rng.integers(0, nb, nb), minlength=nb).astype(np.float64)
        picked = {kept[i] for i in _best_subset(normal, nf, len(kept), n_pen, w)[0]}
        for c in sub:
            hits[c] += c in picked
    return {cols.terms[c - nf][1]: hits[c] / BOOTSTRAP for c in sub}


def _heldout(r_by: dict, j_by: dict, free: Sequence[int], cols_fit: Sequence[int], base_by: dict) -> dict:
    """Linear held-out gains: fitted on one condition's ``(r, J)`` (columns ``cols_fit``), the fraction of the
    other condition's prediction chi-square removed, against the best model alone (``base_by``: each condition's
    ``(r, J)`` at the best model, its physical parameters ``free`` refitted on the first)."""
    out = {}
    for a, b in itertools.permutations(list(r_by), 2):
        ra, ja = base_by[a]
        rb, jb = base_by[b]
        pred = rb + jb[:, list(free)] @ _lstsq(ja[:, list(free)], ra)
        before = float(pred @ pred)
        x = _lstsq(j_by[a][:, list(cols_fit)], r_by[a])
        pm = r_by[b] + j_by[b][:, list(cols_fit)] @ x
        out[f"c{a}->c{b}"] = (before - float(pm @ pm)) / before if before > 0 else 0.0
    return out


def _chi2_free(r: np.ndarray, j: np.ndarray, free: Sequence[int]) -> float:
    res = r + j[:, list(free)] @ _lstsq(j[:, list(free)], r)
    return float(res @ res)


def _labels(records: P.DropRecords) -> np.ndarray:
    """Each residual's block (one per recorded series: channel, condition, leg), in :func:`_residual_columns`'s order."""
    out, k = [], 0
    n = len(records.time_s)
    for ch in P.CHANNEL_ORDER:
        for _ in range(int(np.prod(records.measured[ch].shape[:-1]))):
            out.append(np.full(n, k))
            k += 1
    return np.concatenate(out)


def _linearisations(m, tan, records) -> tuple:
    """``(r, J)`` of every drop and of each condition alone, from one forward pass."""
    r, j = _residual_columns(m, tan, records)
    conds = list(records.conditions)
    by = {c: _residual_columns(m, tan, records, [c]) for c in conds} if len(conds) > 1 else {}
    return r, j, by


def refine(cols: Columns, place: str, first: tuple, theta0, data, records, n_pen: float, *, iterations: int = GN_ITERATIONS,
           progress: Optional[Callable] = None, allowed: Optional[Sequence[int]] = None) -> tuple:
    """Gauss-Newton through the full model for ``place``'s terms, re-chosen at each linearisation: at the point ``z``
    the linear model with every term removed (``r - J_c c``) chooses the subset and its coefficients afresh
    (:func:`choose`), the physical parameters stepping with them; a step that raises the chi-square is halved (at
    most ``HALVINGS`` times per iteration).  ``first``: the screening pass ``(z0, model, tangents, r, J)`` at the best
    model.  ``allowed``: only these terms (combined-vector indices) may be chosen; the refit then starts from
    ``first``'s point with the other terms' coefficients set to zero, whatever its chi-square.  Returns the best
    point seen ``(z, model, tangents, r, J, chi2)`` and the number of forward passes."""
    nf = len(cols.free)
    coef = np.arange(nf, cols.size)
    z, m, tan, r, j = first
    passes, last_sub = 0, None
    if allowed is None:
        best = (z, m, tan, r, j, float(r @ r))
    else:
        keep = set(allowed)
        z = z.copy()
        z[[i for i in coef if i not in keep]] = 0.0
        m, tan, ok = forward_pass(cols, z, theta0, data)
        passes += 1
        r, j = _residual_columns(m, tan, records)
        best = (z, m, tan, r, j, float(r @ r) if ok else math.inf)
        if not ok:
            return best, passes
    for it in range(iterations):
        halvings = 0
        r_eff = best[3] - best[4][:, coef] @ best[0][coef]
        ch = choose(r_eff, best[4], cols, place, n_pen, allowed=allowed)
        z_new = best[0].copy()
        z_new[:nf] += ch.step[:nf]
        z_new[coef] = 0.0
        z_new[list(ch.sub)] = ch.step[nf:]
        converged_sub = last_sub == ch.sub
        last_sub = ch.sub
        while True:
            m, tan, ok = forward_pass(cols, z_new, theta0, data)
            passes += 1
            r, j = _residual_columns(m, tan, records)
            c2 = float(r @ r) if ok else math.inf
            if progress:
                progress(f"beyond the catalogue: {place}", it + 1, np.asarray([c2]))
            if c2 < best[5] or halvings >= HALVINGS:
                break
            halvings += 1
            z_new = best[0] + 0.5 * (z_new - best[0])
        if not c2 < best[5]:
            break
        gain = best[5] - c2
        best = (z_new, m, tan, r, j, c2)
        if converged_sub and gain < GN_TOLERANCE * c2:
            break
    return best, passes


@dataclasses.dataclass
class Discovery:
    """What the beyond-the-catalogue stage found: every place's form (``places``, ranked: the held-out test
    first), the first place's form refitted (``place``, ``terms``, ``coefficients``, ``std_errors`` in
    physical units, ``units``, ``confidence``, ``aliases``), the chi-squares before and after the refit, its
    held-out gains (``"c1->c2"``: fraction of the prediction's chi-square removed), ``significant``, the
    improved model's channels (``model``) and the ``text`` that reads it."""

    places: list
    place: Optional[str]
    terms: list
    coefficients: list
    std_errors: list
    units: list
    confidence: dict
    aliases: dict
    chi2_before: float
    chi2_after: float
    n_residuals: int
    heldout: dict
    significant: bool
    text: str
    free_values: dict = dataclasses.field(default_factory=dict)
    model: Optional[dict] = None
    passes: int = 0
    theta: Optional[np.ndarray] = None  # the best model's full parameter vector, refitted with the term
    rivals: list = dataclasses.field(default_factory=list)  # PlaceForms of other places the recordings barely tell from it
    free_errors: dict = dataclasses.field(default_factory=dict)  # standard errors of ``free_values`` (refitted with the term)

    def readings(self) -> list[str]:
        """One phrase per term: what its coefficient's sign means physically."""
        if self.place is None:
            return []
        pl = PLACES[self.place]
        return [pl.term(t).reading(c) for t, c in zip(self.terms, self.coefficients)]

    def effect(self):
        """The found term as a :mod:`lsdjax.physics.discovered_term` effect (``None`` when nothing was found)."""
        return discovered_effect(self.place, self.terms, self.coefficients) if self.place and self.terms else None

    def params_table(self) -> dict:
        """``{place: {"terms", "coefficients", "units", "reading"}}``: what an improved model's ``params.toml``
        carries in ``[lsdjax.discovered]`` (read back by :func:`lsdjax.catalogue.discovered_of`); empty when
        nothing significant was found."""
        if not (self.significant and self.place):
            return {}
        return {self.place: {"terms": list(self.terms), "coefficients": [float(c) for c in self.coefficients],
                             "units": list(self.units), "reading": "; ".join(dict.fromkeys(self.readings()))}}

    def to_dict(self) -> dict:
        """Plain python types (TOML-ready)."""
        out = {"significant": bool(self.significant), "text": self.text, "chi2_per_sample_before": self.chi2_before / self.n_residuals,
               "chi2_per_sample_after": self.chi2_after / self.n_residuals, "heldout": {k: float(v) for k, v in self.heldout.items()},
               "forward_passes": int(self.passes),
               "places": [{"place": f.place, "terms": list(f.terms), "coefficients": [float(c) for c in f.coefficients],
                           "delta_chi2": float(f.delta_chi2), "delta_bic": float(f.delta_bic),
                           "heldout": {k: float(v) for k, v in f.heldout.items()}, "significant": bool(f.significant),
                           "confidence": {k: float(v) for k, v in f.confidence.items()},
                           "aliases": {k: list(v) for k, v in f.aliases.items()}} for f in self.places]}
        if self.place is not None:
            out.update({"place": self.place, "terms": list(self.terms), "coefficients": [float(c) for c in self.coefficients],
                        "std_errors": [float(e) for e in self.std_errors], "units": list(self.units), "readings": self.readings(),
                        "confidence": {k: float(v) for k, v in self.confidence.items()},
                        "aliases": {k: list(v) for k, v in self.aliases.items()},
                        "rivals": [{"place": f.place, "terms": list(f.terms), "coefficients": [float(c) for c in f.coefficients],
                                    "delta_chi2": float(f.delta_chi2)} for f in self.rivals]})
        return out


_BASES = ("N", "Pa", "kg", "m", "s")  # the order units are written in


def _parse_units(text: str) -> dict:
    """``"N"``, ``"m^2/s^2"``, ``"N s/m"`` -> base exponents (``"1"``: none)."""
    num, _, den = text.partition("/")
    out: dict = {}
    for part, sign in ((num, 1), (den, -1)):
        for tok in part.split():
            if tok == "1":
                continue
            base, _, exp = tok.partition("^")
            out[base] = out.get(base, 0) + sign * (int(exp) if exp else 1)
    return out


def _format_units(u: dict) -> str:
    order = sorted(u, key=lambda b: (_BASES.index(b) if b in _BASES else len(_BASES), b))
    fmt = lambda b, e: b if e == 1 else f"{b}^{e}"  # noqa: E731
    num = " ".join(fmt(b, u[b]) for b in order if u[b] > 0)
    den = " ".join(fmt(b, -u[b]) for b in order if u[b] < 0)
    if not den:
        return num
    return f"{num or '1'}/" + (f"({den})" if " " in den else den)


def coefficient_unit(place: str, term: str) -> str:
    """The unit of a term's coefficient: the place's unit over the term's (``"N s^2/m^2"`` for ``v*|v|`` on a force)."""
    pl = PLACES[place]
    t = pl.term(term)
    target = {"N": {"N": 1}, "Pa": {"Pa": 1}, "1": {}}.get(pl.unit)
    if pl.name == "transducers":
        target = {"main_force_N": {"N": 1}, "stroke_m": {"m": 1}}[t.channel]
    u = dict(target)
    for base, e in _parse_units(t.unit).items():
        u[base] = u.get(base, 0) - e
    return _format_units({b: e for b, e in u.items() if e != 0}) or "1"


def _formula(place: str, terms, coefs, errors) -> str:
    pl = PLACES[place]
    lhs = {"transducers": "reading"}.get(place, pl.target)
    parts = []
    for t, c, e in zip(terms, coefs, errors):
        unit = coefficient_unit(place, t)
        body = f"({c:.3g} +- {e:.2g}) {unit}" if np.isfinite(e) else f"{c:.3g} {unit}"
        parts.append(body + ("" if t == "1" else f" * {t}"))
    return f"{lhs} = " + " + ".join(parts) if parts else f"{lhs} = 0"


def _refined_form(cols: Columns, linear: PlaceForm, point: tuple, chi2_before: float, base_by: dict, records, labels, rng) -> PlaceForm:
    """A place's form at a refitted ``point = (z, model, tangents, r, J, chi2)``: its terms and coefficients, the
    chi-square change against the best model, the held-out gains (each condition's linear model about the point,
    every term removed, against ``base_by``: the best model's own) and each term's bootstrap confidence."""
    z, m, tan, r, j, c2 = point
    nf = len(cols.free)
    n = records.n_residuals
    sub = [i for i in range(nf, cols.size) if z[i] != 0.0]
    coef = np.arange(nf, cols.size)
    g = PlaceForm(linear.place, [cols.terms[i - nf][1] for i in sub], [float(z[i]) for i in sub], c2 - chi2_before,
                  c2 - chi2_before + len(sub) * math.log(n), linear.aliases, {}, refined=True)
    if sub and base_by:
        by = {c: _residual_columns(m, tan, records, [c]) for c in records.conditions}
        by_eff = {c: v[0] - v[1][:, coef] @ z[coef] for c, v in by.items()}
        g.heldout = _heldout(by_eff, {c: v[1] for c, v in by.items()}, list(range(nf)), list(range(nf)) + sub, base_by)
    if sub:
        g.confidence = _confidence(r - j[:, coef] @ z[coef], j, cols, linear.place, n, labels, rng, tuple(sub))
    return g


REFINE_PLACES = 2  # the places with the largest linear gains are fitted through the full model ...
NOTHING_LEFT = 1.1  # ... unless one already leaves chi2/N below this
RIVAL_FRACTION = 0.9  # a second place whose form removes this fraction of the first's chi-square is named beside it
STABLE = 0.6  # a refitted form keeps the terms at least this fraction of the bootstrap resamples choose again


def discover(layout, fit, records: P.DropRecords, params_by_leg: dict, *, carries=(), places: Sequence[str] = tuple(PLACES),
             iterations: int = GN_ITERATIONS, progress: Optional[Callable] = None, seed: int = 0) -> Discovery:
    """The stage: columns, every place's form and held-out test, the best places refitted (module docstring).

    ``layout``, ``fit``: the best model (a :class:`._select.MemberFit` on ``layout``: the baseline or the
    catalogue's answer); ``records``, ``params_by_leg``, ``carries``: the diagnosis's.  ``seed``: the
    bootstrap's resampling; ``iterations``: Gauss-Newton iterations per refitted place, at most.
    """
    data = P.make_data(records, params_by_leg, carries)
    theta0 = np.asarray(fit.theta, dtype=np.float64)
    n = records.n_residuals
    rng = np.random.default_rng(seed)
    labels = _labels(records)
    forms, screened, passes, failed = {}, {}, 0, []
    chi2_before = None
    for cols in columns_of(layout, fit.names, places):
        z0 = cols.start(theta0)
        m, tan, ok = forward_pass(cols, z0, theta0, data)
        passes += 1
        if not ok:  # the places of this group are not tried; the others still are
            failed += cols.places
            continue
        r, j, by = _linearisations(m, tan, records)
        free = list(range(len(cols.free)))
        if chi2_before is None or not cols.from_release:
            # the best model, its physical parameters at their linear optimum (the fit's own, for an optimum), from the
            # free-fall start where there is one, as every other stage
            chi2_before = _chi2_free(r, j, free)
        for place in cols.places:
            ch = choose(r, j, cols, place, n)
            terms = [cols.terms[c - len(cols.free)][1] for c in ch.sub]
            f = PlaceForm(place, terms, [float(v) for v in ch.step[len(free):]], ch.chi2 - ch.chi2_free,
                          ch.chi2 - ch.chi2_free + len(ch.sub) * math.log(n),
                          {cols.terms[k - len(cols.free)][1]: v for k, v in ch.aliases.items() if k in ch.sub}, {})
            if ch.sub and by:
                f.heldout = _heldout({c: v[0] for c, v in by.items()}, {c: v[1] for c, v in by.items()}, free,
                                     free + list(ch.sub), by)
            forms[place] = f
            screened[place] = (cols, (z0, m, tan, r, j), by)
        if progress:
            progress("beyond the catalogue: places", passes, np.asarray([chi2_before]))
    # the places that gain most, linearised at zero, refitted through the full model
    order = sorted((f for f in forms.values() if f.terms), key=lambda f: f.delta_bic)[:REFINE_PLACES]
    refined = {}
    for f in order:
        cols, first, base_by = screened[f.place]
        if refined and min(v[6] for v in refined.values()) / n < NOTHING_LEFT:
            break  # a refitted place already leaves the residuals at the noise: nothing is left for another
        (z, m, tan, r, j, c2), k = refine(cols, f.place, first, theta0, data, records, n, iterations=iterations, progress=progress)
        passes += k
        nf = len(cols.free)
        g = _refined_form(cols, f, (z, m, tan, r, j, c2), chi2_before, base_by, records, labels, rng)
        stable = [i for i in range(nf, cols.size) if z[i] != 0.0 and g.confidence[cols.terms[i - nf][1]] >= STABLE]
        if stable and len(stable) < len(g.terms):
            # a term the resampled series do not choose again is dropped, and the others refitted without it; a refit
            # that fails or explains nothing leaves the form as it was (its confidence shows the unstable term)
            pruned, k = refine(cols, f.place, (z, m, tan, r, j), theta0, data, records, n,
                               iterations=max(iterations // 2, 1), progress=progress, allowed=stable)
            passes += k
            if math.isfinite(pruned[5]) and pruned[5] < chi2_before:
                (z, m, tan, r, j, c2) = pruned
                g = _refined_form(cols, f, pruned, chi2_before, base_by, records, labels, rng)
        sub = [i for i in range(nf, cols.size) if z[i] != 0.0]
        forms[f.place] = g
        refined[f.place] = (cols, z, m, r, j, sub, c2)
    ranked = sorted(forms.values(), key=lambda f: (not f.significant, not f.refined, f.delta_bic))
    top = next((f for f in ranked if f.refined and f.terms), None)
    unsolved = (f"; the drops failed to integrate with the terms of {', '.join(failed)} (not tried)" if failed else "")
    if top is None:
        return Discovery(ranked, None, [], [], [], [], {}, {}, chi2_before if chi2_before is not None else math.nan,
                         chi2_before if chi2_before is not None else math.nan, n, {}, False,
                         "no place of the model gains from a term of its library" + unsolved, passes=passes)
    cols, z, m, r, j, sub, _ = refined[top.place]
    nf = len(cols.free)
    idx = list(range(nf)) + sub
    a = j[:, idx]
    s = np.where(np.sqrt(np.sum(a * a, axis=0)) > 0, np.sqrt(np.sum(a * a, axis=0)), 1.0)
    scale2 = max(float(r @ r) / max(n - len(idx), 1), 1.0)  # the chi-square per degree of freedom, when above 1
    cov = np.linalg.pinv((a / s).T @ (a / s)) / np.outer(s, s) * scale2
    errors = [float(e) for e in np.sqrt(np.clip(np.diag(cov)[nf:], 0.0, None))]
    free_errors = {nm: float(e) for nm, e in zip(cols.free_names, np.sqrt(np.clip(np.diag(cov)[:nf], 0.0, None)))}
    d = Discovery(ranked, top.place, list(top.terms), list(top.coefficients), errors,
                  [coefficient_unit(top.place, t) for t in top.terms], top.confidence, top.aliases, chi2_before,
                  chi2_before + top.delta_chi2, n, top.heldout, top.significant, "",
                  {nm: float(v) for nm, v in zip(cols.free_names, z[:nf])}, m, passes)
    # another place whose refitted form explains nearly as much and passes the same tests: the recordings barely tell them apart
    d.rivals = [f for f in ranked if f.refined and f is not top and f.terms and f.significant
                and f.delta_chi2 <= RIVAL_FRACTION * top.delta_chi2]
    d.free_errors = free_errors
    d.theta = theta0.copy()
    d.theta[list(cols.free)] = z[:nf]
    d.text = sentence(d) + unsolved
    return d


def sentence(d: Discovery) -> str:
    """The finding in words: where, the form with units and errors, what it means, what it gains."""
    if d.place is None:
        return "no place of the model gains from a term of its library"
    pl = PLACES[d.place]
    words = "; ".join(dict.fromkeys(d.readings()))
    gains = ", ".join(f"{k} {100 * g:.1f} %" for k, g in d.heldout.items())
    alias = "".join(f"; {t} stands for {', '.join(v)} too (indistinguishable on these drops)" for t, v in d.aliases.items())
    conf = ", ".join(f"{t} {100 * c:.0f} %" for t, c in d.confidence.items())
    head = ("missing physics at " if d.significant else "the best place, not significant: ") + pl.title
    rival = "".join(
        f"; the recordings barely tell it from {PLACES[f.place].title}: "
        f"{_formula(f.place, f.terms, f.coefficients, [math.nan] * len(f.terms))} "
        f"({'; '.join(dict.fromkeys(PLACES[f.place].term(t).reading(c) for t, c in zip(f.terms, f.coefficients)))}), "
        f"which removes {100 * f.delta_chi2 / (d.chi2_after - d.chi2_before):.0f} % as much chi-square" for f in d.rivals)
    return (f"{head}: {_formula(d.place, d.terms, d.coefficients, d.std_errors)} ({words}){alias}{rival}; "
            f"chi2/N {d.chi2_before / d.n_residuals:.3f} -> {d.chi2_after / d.n_residuals:.3f}"
            + (f", held-out gains {gains}" if gains else ", one drop condition: no held-out test")
            + (f"; bootstrap confidence of the terms: {conf}" if conf else ""))
