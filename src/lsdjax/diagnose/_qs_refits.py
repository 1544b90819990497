"""Each damper's quasi-static parameters refitted with a candidate effect, along a path of its values.

What the carry (:mod:`._carry`) interpolates: for a candidate that the quasi-static tests see
(seal viscosity, the cylinder wall's compliance), the paper's quasi-static parameters identified
without it would absorb it, so they are re-identified at a path of the candidate's values, with
the quasi-static problem of :mod:`lsdjax.fit` (its residual, weak prior and bounded coordinates).
"""

from __future__ import annotations

import functools
from typing import Callable, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..data import Dataset
from ..fit import PAPER_START, PRIOR_WEIGHT, QS_NAMES, FitError, pack, qs_data, qs_motion, qs_residual, to_physical, unpack
from ..optimize import levenberg_marquardt, stack
from ..params import DamperParams, Parameters
from ..systems import DamperModel, QuasiStatic


@functools.lru_cache(maxsize=8)
def _qs_effect_residual(speed_m_s: float, amplitude_m: float, names: tuple):
    """The quasi-static residual (with the prior) whose model carries one extra effect, passed as data:
    one compiled program for every value of the effect's parameters."""
    def residual(u, a):
        d0, dat, effect, base, u_start = a
        system = QuasiStatic(model=DamperModel(effects=DamperModel().effects + (effect,)), speed_m_s=speed_m_s,
                             amplitude_m=amplitude_m)
        r = qs_residual(base.replace(damper=unpack(u, names, d0)), system, dat)
        return jnp.concatenate([r, PRIOR_WEIGHT * (u - u_start)])

    return residual


def qs_refits(dataset: Dataset, dampers: list[int], base: Parameters, sets: dict, effect_type, parameter: str,
              values: Sequence[float], *, max_iterations: int = 12, progress: Optional[Callable] = None) -> list[dict]:
    """Each damper's quasi-static parameters refitted with an extra effect, along a path of its values.

    ``effect_type(**{parameter: value})`` is the effect at each of ``values`` (in path order);
    ``sets``: damper -> identified parameters, the first step's start.  Each step refits
    :data:`lsdjax.fit.QS_NAMES` of every damper with a quasi-static test (one vmapped
    Levenberg-Marquardt problem, the reduced quasi-static model carrying the effect) from the
    previous step's optimum: a continuation, since the optimum moves far along the path (a
    cylinder wall of 1.2e-9 1/Pa is absorbed by a bulk modulus 2.8 times the rigid wall's) and a
    cold start can stop in a worse minimum.  ``max_iterations`` 12: from the previous step the
    refits converge within that where the effect can be absorbed (benchmarks/RESULTS.md, "Notes
    moved from the code"); where it cannot, the parameters run to their bounds and more
    iterations only refine a chi-square already far above the noise (an upper bound there).

    Returns one dict per step: ``{damper: (params, sse_N2, n_samples, du_dvalue)}``:
    ``sse_N2`` the sum of squared force residuals at the optimum; ``du_dvalue`` (per name) how the
    optimum moves with the value in the fit's unconstrained coordinates, by the implicit-function
    theorem on the Gauss-Newton normal equations, ``-(J_u^T J_u)^-1 J_u^T dr/dvalue``: exact where
    the refit converged, it lets :mod:`._carry` interpolate the path by cubic
    Hermite segments.
    """
    tests = {t.damper: t for t in dataset.quasi_static() if t.damper in dampers}
    fit_d = [d for d in dampers if d in tests]
    if not fit_d or not len(values):
        return [{} for _ in values]
    system = qs_motion([tests[d] for d in fit_d])
    data = qs_data([tests[d] for d in fit_d], system)
    names = QS_NAMES
    key = (float(system.speed_m_s), float(system.amplitude_m), tuple(names))
    residual = _qs_effect_residual(*key)
    path_derivative = _qs_path_derivative(*key, effect_type, parameter)
    d0 = stack([DamperParams(**{**PAPER_START, **{k: v for k, v in sets[d].items() if k in PAPER_START}})
                        for d in fit_d])
    bases = stack([base] * len(fit_d))
    u = np.asarray(pack(d0, names))
    norm2 = np.asarray(data.norm) ** 2
    out = []
    for k, value in enumerate(values):
        effect = effect_type(**{parameter: float(value)})
        args = (d0, data, stack([effect] * len(fit_d)), bases, jnp.asarray(u))
        res = levenberg_marquardt(residual, u, args, max_iterations=max_iterations,
                                  progress=(lambda i, c, k=k: progress(k, i, c)) if progress else None)
        cost = np.asarray(res.cost) - PRIOR_WEIGHT**2 * np.sum((res.u - u) ** 2, axis=1)
        if not np.all(np.isfinite(res.u)) or not np.all(np.isfinite(cost)):
            bad = [d for d, c in zip(fit_d, cost) if not np.isfinite(c)]
            raise FitError(f"quasi-static refit with {effect_type.__name__}.{parameter} = {value:g} (step {k + 1} of "
                             f"{len(values)}): the reduced quasi-static model failed to integrate for damper(s) {bad}")
        du = np.asarray(path_derivative(jnp.asarray(res.u), jnp.asarray(float(value)), d0, data, bases, jnp.asarray(u)))
        u = np.asarray(res.u)
        step = {}
        for i, d in enumerate(fit_d):
            vals = {n: float(to_physical(n, jnp.asarray(u[i, j]))) for j, n in enumerate(names)}
            step[d] = (vals, float(cost[i] * norm2[i]), int(tests[d].n_samples), dict(zip(names, map(float, du[i]))))
        out.append(step)
    return out


@functools.lru_cache(maxsize=8)
def _qs_path_derivative(speed_m_s: float, amplitude_m: float, names: tuple, effect_type, parameter: str):
    """``du/dvalue`` of each damper's quasi-static optimum (see :func:`qs_refits`), vmapped."""
    residual = _qs_effect_residual(speed_m_s, amplitude_m, names)

    def one(u, value, d0, dat, base, u_start):
        f = lambda uu, vv: residual(uu, (d0, dat, effect_type(**{parameter: vv}), base, u_start))
        ju = jax.jacfwd(f, argnums=0)(u, value)
        jv = jax.jacfwd(f, argnums=1)(u, value)
        return -jnp.linalg.solve(ju.T @ ju, ju.T @ jv)

    return programs.jit(jax.vmap(one, in_axes=(0, None, 0, 0, 0, 0)))
