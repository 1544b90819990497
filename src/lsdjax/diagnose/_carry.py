"""The quasi-static tests carried along: a damper-side candidate re-identifies the quasi-static parameters.

Why.  The baseline's compressibility and friction parameters (``T.QS_NAMES``) are identified
from the quasi-static tests *without* any candidate effect.  An effect that those tests see
(the catalogue's ``quasi_static`` flag: the cylinder wall's compliance) is then absorbed
there: the wall's compliance ``c_w`` adds to the liquid's ``1 / B``, and the quasi-static fit
returns a softer bulk modulus that reproduces the tests at their noise floor.  A drop fit of
the wall on top of those sets counts the compliance twice; measured on a wall campaign
(``c_w = 8.41e-10`` 1/Pa, baseline identified from the campaign itself), the plain candidate
lowered the criterion by 14,339 but failed the held-out test (+17 % / -16 %), and the answer
was a false "none".

What.  :func:`profile` refits every damper's quasi-static parameters with the effect in the
reduced quasi-static model at a path of values of its parameter (:func:`lsdjax.fit._stages.qs_refits`,
a continuation from the baseline sets) and records, per damper, how far each parameter moved
(in the fit's unconstrained coordinate) and the quasi-static chi-square at each value.  The
:class:`Carry` interpolates both (monotone piecewise cubic, PCHIP: local, no overshoot where the
quasi-static fit reaches a bound).  In a diagnosis layout (:class:`._problem.Layout`) every
member that frees the candidate gets damper sets that follow its parameter
(:func:`._problem.carried`), inside the same compiled program; the quasi-static chi-square's
change is added to the member's chi-square (:func:`qs_delta_chi2`), so the criterion counts
the quasi-static tests too.  The candidate's parameter count stays its own: the quasi-static
parameters were already counted in the baseline and are profiled, not added.

Measured on that wall campaign (``tests/test_carry.py`` checks the interpolation against a
direct refit): the refitted bulk modulus follows ``1 / B(c_w) + c_w = 1.86e-9`` 1/Pa within
0.5 % up to ``c_w = 1e-9``; above about ``1.3e-9`` the quasi-static fit can no longer absorb
the wall (``C_B`` at its bound 40) and its chi-square per sample rises from 1.0 to 2.5 and 150.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Optional

import jax.numpy as jnp
import numpy as np

from ..catalogue import CATALOGUE
from ..fit import _transforms as T
from ._locate import noise_rms

CARRY_KNOTS = 8  # values of the candidate's parameter along which the quasi-static parameters are refitted


@dataclasses.dataclass(frozen=True)
class Carry:
    """How one candidate's parameter moves every damper's quasi-static parameters (hashable: tuples).

    ``knots``: the parameter's values (from its neutral value towards its far bound) where the
    quasi-static tests were refitted; ``coef``: PCHIP coefficients ``(4, knots - 1, legs, names)``
    of the shift of each leg's parameter in the fit's unconstrained coordinate (0 at the first
    knot; 0 for a leg without a quasi-static test), in ``t = (x - knots[0]) / (knots[-1] -
    knots[0])``; ``qs_chi2``: the same for the quasi-static tests' total chi-square
    (``(4, knots - 1)``); ``qs_chi2_knots``: its values at the knots; ``n_qs``: their samples.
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

    def _t(self, value, xp):
        k0, k1 = self.knots[0], self.knots[-1]
        return xp.clip((value - k0) / (k1 - k0), 0.0, 1.0)

    def _eval(self, coef, value, xp):
        t_knots = (np.asarray(self.knots) - self.knots[0]) / (self.knots[-1] - self.knots[0])
        t = self._t(value, xp)
        i = xp.clip(xp.searchsorted(xp.asarray(t_knots), t, side="right") - 1, 0, len(self.knots) - 2)
        c = xp.asarray(coef)
        dt = t - xp.asarray(t_knots)[i]
        ci = c[:, i]
        return ((ci[0] * dt + ci[1]) * dt + ci[2]) * dt + ci[3]

    def delta_u(self, value, xp=jnp):
        """The shift ``(legs, names)`` of each leg's quasi-static parameters (unconstrained) at ``value``.

        Values beyond the knots are clipped to them: the parameter's other side of neutral shifts
        nothing, and the catalogue's bound is the last knot or near it."""
        return self._eval(self.coef, value, xp)

    def qs_residual(self, value, xp=jnp):
        """One residual whose square is the quasi-static tests' chi-square at ``value`` above its lowest
        along the path, plus 1 (which keeps the square root smooth at that lowest point, where the
        interpolant's slope is 0): appended to every member's residuals, so the fits and the
        criterion count the quasi-static tests."""
        q = self._eval(self.qs_chi2, value, xp) - min(self.qs_chi2_knots)
        return xp.sqrt(xp.maximum(q, 0.0) + 1.0)

    def qs_delta_chi2(self, value) -> float:
        """The quasi-static tests' chi-square at ``value`` minus at the first knot (the paper's model)."""
        return float(self._eval(self.qs_chi2, float(value), np)) - float(self.qs_chi2_knots[0])

    def sets_at(self, value, sets: dict) -> dict:
        """``sets`` (damper -> parameters) with the quasi-static parameters shifted to ``value`` (host)."""
        du = np.asarray(self.delta_u(float(value), np))
        out = {d: dict(v) for d, v in sets.items()}
        for i, d in enumerate(self.legs):
            for j, q in enumerate(self.names):
                if du[i, j] != 0.0 and d in out:
                    out[d][q] = float(T.to_physical(q, T.to_unconstrained(q, out[d][q]) + du[i, j]))
        return out


def knots_of(name: str, n: int = CARRY_KNOTS) -> np.ndarray:
    """The path of a quasi-static candidate's parameter: ``n`` values from its neutral value to its scan
    range's far end (:meth:`lsdjax.catalogue.Candidate.scan_range`, 80 % of the way to the bound
    farther from neutral), spaced quadratically: the refitted parameters move fastest next to
    neutral on a stiff liquid (Table 4's: the bulk modulus 974 -> 1266 MPa and C_B 12 -> 29 by
    2.7e-10 1/Pa of wall), where uniform knots left the interpolation 4.6 % off a direct refit."""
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
    (:func:`._locate.noise_rms`), as the drops' does.
    """
    from scipy.interpolate import PchipInterpolator

    from ..fit._stages import qs_refits

    cand = CATALOGUE[name]
    p = cand.fit[0]
    knots = knots_of(name, n_knots)
    tests = {t.damper: t for t in dataset.quasi_static() if t.damper in legs}
    if not tests:
        return None
    steps = qs_refits(dataset, list(legs), base, sets, [cand.make({p: float(v)}) for v in knots], progress=progress)
    names = tuple(T.QS_NAMES)
    u = np.zeros((len(knots), len(legs), len(names)))
    chi2 = np.zeros(len(knots))
    for k, step in enumerate(steps):
        for i, d in enumerate(legs):
            if d in step:
                vals, sse, _ = step[d]
                u[k, i] = [float(T.to_unconstrained(q, vals[q])) for q in names]
                chi2[k] += sse / max(noise_rms(tests[d].force_N), 1e-12) ** 2
    du = u - u[:1]
    t = (knots - knots[0]) / (knots[-1] - knots[0])
    c = PchipInterpolator(t, du, axis=0).c  # (4, knots - 1, legs, names)
    c_chi = PchipInterpolator(t, chi2).c
    return Carry(name, p, tuple(float(x) for x in knots), tuple(legs), names, _tuples(c), _tuples(c_chi),
                 tuple(float(x) for x in chi2), int(sum(len(tests[d].force_N) for d in tests)))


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
