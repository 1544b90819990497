"""The quasi-static tests carried along: a damper-side candidate re-identifies the quasi-static parameters.

Why.  The baseline's compressibility and friction parameters (``lsdjax.fit.QS_NAMES``) are identified
from the quasi-static tests *without* any candidate effect.  An effect that those tests see
(the catalogue's ``quasi_static`` flag: the cylinder wall's compliance) is then absorbed
there: the wall's compliance ``c_w`` adds to the liquid's ``1 / B``, and the quasi-static fit
returns a softer bulk modulus that reproduces the tests at their noise floor.  A drop fit of
the wall on top of those sets counts the compliance twice, so a real wall can fail the held-out
test and the diagnosis answer a false "none" (benchmarks/RESULTS.md, "Notes moved from the code").

What.  :func:`profile` refits every damper's quasi-static parameters with the effect in the
reduced quasi-static model at a path of values of its parameter (:func:`._qs_refits.qs_refits`,
a continuation from the baseline sets) and records, per damper, how far each parameter moved
(log for the parameters the fit bounds on a log scale), how fast (the implicit-function theorem) and the
quasi-static chi-square at each value.  The :class:`Carry` interpolates both by cubic Hermite
segments.  In a diagnosis layout (:class:`._problem.Layout`) every
member that frees the candidate gets damper sets that follow its parameter
(:func:`._problem.carried`), inside the same compiled program; the quasi-static chi-square's
change is added to the member's chi-square (:func:`qs_delta_chi2`), so the criterion counts
the quasi-static tests too.  The candidate's parameter count stays its own: the quasi-static
parameters were already counted in the baseline and are profiled, not added.

Up to a limit the refitted liquid absorbs the wall (``1 / B(c_w) + c_w`` stays about constant);
beyond it ``C_B`` reaches its bound and the quasi-static chi-square rises, which the carry counts
against the candidate (``tests/test_carry.py`` checks the interpolation against a direct refit;
the numbers on a wall campaign are in benchmarks/RESULTS.md, "Notes moved from the code").
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Optional

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..catalogue import CATALOGUE
from ..fit import BOUNDS, QS_NAMES, to_unconstrained
from ._locate import noise_rms

CARRY_KNOTS = 8  # values of the candidate's parameter along which the quasi-static parameters are refitted


class CarryArrays(eqx.Module):
    """A :class:`Carry`'s numbers as arrays, which the compiled fits read as data (:class:`._problem.Data`'s
    ``carry``): a new campaign's carry then reuses the programs another campaign compiled (as
    compile-time constants they would cost a compilation per campaign: benchmarks/RESULTS.md,
    "A campaign's first diagnosis").

    ``knots`` ``(K,)``; ``coef`` ``(4, K - 1, legs, names)``; ``qs_chi2`` ``(4, K - 1)``;
    ``qs_min``: the lowest quasi-static chi-square at the knots."""

    knots: jnp.ndarray
    coef: jnp.ndarray
    qs_chi2: jnp.ndarray
    qs_min: jnp.ndarray


def hermite(knots, coef, value, xp=jnp):
    """A piecewise cubic ``coef`` ``(4, K - 1, ...)`` (highest power first, in ``t = (x - knots[0]) /
    (knots[-1] - knots[0])`` from each segment's start) at ``value``, clipped to the knots' range."""
    knots = xp.asarray(knots)
    t_knots = (knots - knots[0]) / (knots[-1] - knots[0])
    t = xp.clip((value - knots[0]) / (knots[-1] - knots[0]), 0.0, 1.0)
    i = xp.clip(xp.searchsorted(t_knots, t, side="right") - 1, 0, knots.shape[0] - 2)
    ci = xp.asarray(coef)[:, i]
    dt = t - t_knots[i]
    return ((ci[0] * dt + ci[1]) * dt + ci[2]) * dt + ci[3]


def delta_u(arrays: CarryArrays, value, xp=jnp):
    """The shift ``(legs, names)`` of each leg's quasi-static parameters (in :func:`to_natural`'s
    coordinate) at ``value``; on a :class:`CarryArrays` (traced) or a :class:`Carry` (``xp=numpy``).

    Values beyond the knots are clipped to them: the parameter's other side of neutral shifts
    nothing, and the catalogue's bound is the last knot or near it."""
    return hermite(arrays.knots, arrays.coef, value, xp)


def qs_residual(arrays: CarryArrays, value, xp=jnp):
    """One residual whose square is the quasi-static tests' chi-square at ``value`` above its lowest
    along the path, plus 1 (which keeps the square root smooth at that lowest point, where the
    interpolant's slope is 0): appended to every member's residuals, so the fits and the
    criterion count the quasi-static tests.  On a :class:`CarryArrays` (traced) or a :class:`Carry`
    (``xp=numpy``)."""
    q = hermite(arrays.knots, arrays.qs_chi2, value, xp) - arrays.qs_min
    return xp.sqrt(xp.maximum(q, 0.0) + 1.0)


@dataclasses.dataclass(frozen=True)
class CarrySpec:
    """What a :class:`._problem.Layout` keeps of a :class:`Carry`: its structure (which candidate's
    parameter moves which quasi-static parameters), not its numbers."""

    candidate: str
    parameter: str
    names: tuple


@dataclasses.dataclass(frozen=True)
class Carry:
    """How one candidate's parameter moves every damper's quasi-static parameters.

    ``knots``: the parameter's values (from its neutral value towards its far bound) where the
    quasi-static tests were refitted; ``coef``: cubic Hermite coefficients ``(4, knots - 1, legs, names)``
    of the shift of each leg's parameter in :func:`to_natural`'s coordinate (0 at the first
    knot; 0 for a leg without a quasi-static test), in ``t = (x - knots[0]) / (knots[-1] -
    knots[0])`` (:func:`hermite`); ``qs_chi2``: the same for the quasi-static tests' total chi-square
    (``(4, knots - 1)``); ``qs_chi2_knots``: its values at the knots; ``n_qs``: their samples;
    ``neutral``: damper -> its quasi-static parameters refitted at the first knot (the paper's
    model on this campaign's quasi-static tests), the reference the shifts are relative to.
    The compiled fits see :attr:`spec` (in the layout) and :meth:`arrays` (in the data); :func:`delta_u`
    and :func:`qs_residual` evaluate either.
    """

    candidate: str
    parameter: str
    knots: tuple
    legs: tuple
    names: tuple
    coef: tuple
    qs_chi2: tuple
    qs_chi2_knots: tuple
    n_qs: int
    neutral: dict = dataclasses.field(default_factory=dict)

    @property
    def spec(self) -> CarrySpec:
        return CarrySpec(self.candidate, self.parameter, self.names)

    def arrays(self) -> CarryArrays:
        return CarryArrays(jnp.asarray(self.knots), jnp.asarray(self.coef), jnp.asarray(self.qs_chi2),
                           jnp.asarray(self.qs_min))

    @property
    def qs_min(self) -> float:
        return min(self.qs_chi2_knots)

    def qs_delta_chi2(self, value) -> float:
        """The quasi-static tests' chi-square at ``value`` minus at the first knot (the paper's model)."""
        return float(hermite(self.knots, self.qs_chi2, float(value), np)) - float(self.qs_chi2_knots[0])

    def sets_at(self, value, sets: dict) -> dict:
        """``sets`` (damper -> parameters) with the quasi-static parameters shifted to ``value`` (host)."""
        du = np.asarray(delta_u(self, float(value), np))
        out = {d: dict(v) for d, v in sets.items()}
        for i, d in enumerate(self.legs):
            for j, q in enumerate(self.names):
                if du[i, j] != 0.0 and d in out:
                    out[d][q] = float(from_natural(q, to_natural(q, out[d][q]) + du[i, j]))
        return out


def to_natural(q: str, x, xp=np):
    """The coordinate the path is interpolated in: ``log x`` for a parameter the fit bounds on a log
    scale, ``x`` itself for a linear one.  Not the fit's bounded coordinate: near a bound (C_B runs
    to 40 where the wall can no longer be absorbed) that one steepens without limit, and a cubic
    through it overshoots (benchmarks/RESULTS.md, "Notes moved from the code")."""
    return xp.log(x) if BOUNDS[q][2] == "log" else x


def from_natural(q: str, y, xp=np):
    return xp.exp(y) if BOUNDS[q][2] == "log" else y


def _natural_slope(q: str, u: float) -> float:
    """d(natural coordinate)/du of :func:`lsdjax.fit.to_physical` at ``u``."""
    lo, hi, kind = BOUNDS[q]
    s = 1.0 / (1.0 + np.exp(-u))
    return (np.log(hi) - np.log(lo) if kind == "log" else hi - lo) * s * (1.0 - s)


def knots_of(name: str, n: int = CARRY_KNOTS) -> np.ndarray:
    """The path of a quasi-static candidate's parameter: ``n`` values from its neutral value to its scan
    range's far end (:meth:`lsdjax.catalogue.Candidate.scan_range`, 80 % of the way to the bound
    farther from neutral), spaced quadratically: the refitted parameters move fastest next to
    neutral on a stiff liquid, so the knots crowd there (benchmarks/RESULTS.md, "Notes moved from
    the code")."""
    cand = CATALOGUE[name]
    if len(cand.fit) != 1:
        raise ValueError(f"{name}: carrying the quasi-static tests needs a one-parameter candidate; it fits {cand.fit}")
    p = cand.fit[0]
    a, b = cand.neutral(p), cand.scan_range(p)[1]
    return a + (b - a) * np.linspace(0.0, 1.0, n) ** 2


def profile(dataset, legs, base, sets: dict, name: str, *, n_knots: int = CARRY_KNOTS,
            progress: Optional[Callable] = None) -> Optional[Carry]:
    """The :class:`Carry` of candidate ``name`` on ``dataset`` (``None`` without quasi-static tests).

    ``sets``: the baseline damper sets (the refits start from them; the shifts are relative
    to the refit at the neutral value, so a baseline given from another campaign is shifted
    consistently).  The chi-square uses each quasi-static record's own noise estimate
    (:func:`._locate.noise_rms`), as the drops' does.  Between the knots the path is a cubic
    Hermite segment on the refits' values *and* their exact slopes (implicit-function theorem,
    :func:`._qs_refits.qs_refits`): the quasi-static tests pin the liquid to a narrow
    valley, which an interpolant of the values alone (PCHIP) leaves between the knots, raising
    the quasi-static chi-square and biasing a fitted wall (benchmarks/RESULTS.md, "Notes moved
    from the code").
    """
    from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

    from ._qs_refits import qs_refits

    cand = CATALOGUE[name]
    p = cand.fit[0]
    knots = knots_of(name, n_knots)
    tests = {t.damper: t for t in dataset.quasi_static() if t.damper in legs}
    if not tests:
        return None
    steps = qs_refits(dataset, list(legs), base, sets, cand.module, p, [float(v) for v in knots], progress=progress)
    names = tuple(QS_NAMES)
    u, du_dv = (np.zeros((len(knots), len(legs), len(names))) for _ in range(2))
    chi2 = np.zeros(len(knots))
    for k, step in enumerate(steps):
        for i, d in enumerate(legs):
            if d in step:
                vals, sse, _, du = step[d]
                s2 = max(noise_rms(tests[d].force_N), 1e-12) ** 2
                u[k, i] = [float(to_natural(q, vals[q])) for q in names]
                uu = [float(to_unconstrained(q, vals[q])) for q in names]
                du_dv[k, i] = [_natural_slope(q, x) * du[q] for q, x in zip(names, uu)]
                chi2[k] += sse / s2
    span = knots[-1] - knots[0]
    t = (knots - knots[0]) / span
    c = CubicHermiteSpline(t, u - u[:1], du_dv * span, axis=0).c  # (4, knots - 1, legs, names)
    # the chi-square by its values alone (PCHIP: within its knots' range on every segment). Its slope (the
    # optimum's partial derivative) is exact only at a converged refit, so a Hermite segment through it can
    # dip below both knots it joins (benchmarks/RESULTS.md): a gain no wall gives
    c_chi = PchipInterpolator(t, chi2).c
    return Carry(name, p, tuple(float(x) for x in knots), tuple(legs), names, _tuples(c), _tuples(c_chi),
                 tuple(float(x) for x in chi2), int(sum(len(tests[d].force_N) for d in tests)),
                 {d: dict(steps[0][d][0]) for d in legs if d in steps[0]})


def exact_sets(carry: Carry, dataset, base, sets: dict, value: float) -> tuple[dict, float]:
    """``sets`` with the quasi-static parameters refitted *at* ``value`` (one more refit, from the
    interpolated path's nearest knot below it): the improved model's sets, and the quasi-static
    chi-square there.  Returns ``(sets, chi2)``."""
    from ._qs_refits import qs_refits

    cand = CATALOGUE[carry.candidate]
    k = max(int(np.searchsorted(carry.knots, value, side="right")) - 1, 0)
    start = carry.sets_at(carry.knots[k], sets)
    step = qs_refits(dataset, list(carry.legs), base, start, cand.module, carry.parameter, [carry.knots[k], float(value)])[-1]
    tests = {t.damper: t for t in dataset.quasi_static()}
    out = {d: dict(v) for d, v in sets.items()}
    chi2 = 0.0
    for d, (vals, sse, *_rest) in step.items():
        out[d].update(vals)
        chi2 += sse / max(noise_rms(tests[d].force_N), 1e-12) ** 2
    return out, chi2


def _tuples(a):
    a = np.asarray(a)
    return float(a) if a.ndim == 0 else tuple(_tuples(x) for x in a)


def describe(carry: Carry, sets: dict) -> str:
    """A sentence for the report: the path, how far the first leg's bulk modulus moves along it, and the
    quasi-static tests' chi-square per sample at its ends."""
    cand = CATALOGUE[carry.candidate]
    unit = cand.unit(carry.parameter)
    d = carry.legs[0]
    q = "liquid_bulk_modulus_Pa"
    ends = [carry.sets_at(v, sets)[d][q] for v in (carry.knots[0], carry.knots[-1])]
    per = [c / max(carry.n_qs, 1) for c in carry.qs_chi2_knots]
    above = [k for k, x in enumerate(per) if x - per[0] > 1.0]
    rise = (f", {per[above[0]]:.3g} at {carry.knots[above[0]]:.3g} (where the quasi-static fit can no longer absorb it)"
            if above else ", within 1 of that all along")
    return (f"{carry.candidate} carries the quasi-static tests along: every damper's quasi-static parameters refitted "
            f"with it at {len(carry.knots)} values of {carry.parameter} from {carry.knots[0]:.3g} to {carry.knots[-1]:.3g} {unit} "
            f"(damper {d}'s {q} {ends[0] / 1e6:.0f} -> {ends[1] / 1e6:.0f} MPa); the quasi-static chi2/N is "
            f"{per[0]:.3f} at {carry.knots[0]:.3g}{rise}.")
