"""What a sweep reports: statistics of the outputs, exceedance of limits, sensitivities.

Statistics are taken over the successful samples only (a failed solve is counted and listed,
never averaged).  Sensitivities are local, ``d log(output) / d log(input)`` at the mean set by
forward-mode autodiff, and cross-checked by :func:`regression_check`, the least-squares slopes of
log outputs on log inputs over the samples (average slopes over the sampled ranges).
"""

from __future__ import annotations

import functools

import numpy as np

from ._program import CONTINUOUS, OUTPUTS, _Constant, _one_landing
from ._sampling import INPUTS, SPREAD_PARAMS

# Short names accepted for the limits of the continuous outputs (the full names work too).
LIMIT_ALIASES = {"force_N": "peak_main_force_N", "aux_force_N": "peak_aux_force_N", "stroke_m": "max_stroke_m",
                 "accel_m_s2": "peak_accel_m_s2"}


def statistics(outputs, ok, limits: dict):
    """Mean, std, 1/50/99 % quantiles of each output over the successful samples; exceedance probabilities.

    ``outputs`` is ``(n, len(OUTPUTS))``, ``ok`` ``(n,)`` bool, ``limits`` ``{name: limit}`` with
    names from :data:`OUTPUTS` or :data:`LIMIT_ALIASES`.  Returns ``(stats, exceed)``:
    ``stats[output] = {"mean", "std", "q01", "q50", "q99"}`` and
    ``exceed[name] = {"limit", "probability", "count"}`` (the share and number of successful
    samples above the limit).
    """
    good = outputs[ok]
    stats = {}
    for j, name in enumerate(OUTPUTS):
        x = good[:, j]
        stats[name] = {"mean": float(np.mean(x)), "std": float(np.std(x, ddof=1)) if len(x) > 1 else 0.0,
                       "q01": float(np.quantile(x, 0.01)), "q50": float(np.quantile(x, 0.5)), "q99": float(np.quantile(x, 0.99))}
    exceed = {}
    for key, lim in limits.items():
        j = OUTPUTS.index(LIMIT_ALIASES.get(key, key))
        exceed[key] = {"limit": lim, "probability": float(np.mean(good[:, j] > lim)), "count": int(np.sum(good[:, j] > lim))}
    return stats, exceed


def sensitivities(base, velocity_m_s: float, mass_kg: float, landing=None):
    """``d log(output) / d log(input)`` at the mean set and one landing condition (forward-mode autodiff).

    Returns ``{output: {input: value}}`` for the :data:`CONTINUOUS` outputs and the
    :data:`INPUTS` (the spread damper parameters, touchdown velocity [m/s], upper mass [kg]),
    solved at the sweep's default tolerance.
    """
    import jax.numpy as jnp

    from ..systems import Landing

    landing = Landing() if landing is None else landing
    x0 = jnp.asarray([float(getattr(base.damper, k)) for k in SPREAD_PARAMS] + [velocity_m_s, mass_kg])
    jac = np.asarray(_jacobian_program(_Constant(landing), _Constant(base))(jnp.log(x0)))
    return {CONTINUOUS[j]: {INPUTS[i]: float(jac[j, i]) for i in range(len(INPUTS))} for j in range(len(CONTINUOUS))}


@functools.lru_cache(maxsize=4)
def _jacobian_program(landing: _Constant, base: _Constant):
    """jit(jacfwd) of the log outputs in the log inputs for one model and base set (kept, like the batch program,
    so a second sweep of the same set is not traced again)."""
    import jax
    import jax.numpy as jnp

    def outs(logx):
        x = jnp.exp(logx)
        d = {k: x[i] for i, k in enumerate(SPREAD_PARAMS)}
        o, _, _ = _one_landing(landing.tree, base.tree, d, x[-2], x[-1], forward_mode=True)
        return jnp.log(o[:len(CONTINUOUS)])

    return jax.jit(jax.jacfwd(outs))


def regression_check(samples, outputs, ok):
    """Least-squares slopes of log outputs on log inputs over the successful samples (the sample-based
    counterpart of :func:`sensitivities`, all inputs fitted jointly).

    Returns ``{output: {input: slope}}`` like :func:`sensitivities`; inputs that do not vary
    over the samples get 0.
    """
    x = np.column_stack([np.log(samples.damper[k]) for k in SPREAD_PARAMS] + [np.log(samples.velocity_m_s), np.log(samples.upper_mass_kg)])[ok]
    out = {}
    for j in range(len(CONTINUOUS)):
        y = np.log(outputs[ok, j])
        xc = x - x.mean(0)
        keep = xc.std(0) > 0  # a fixed input (e.g. the mass range lo == hi) has no slope
        coef = np.zeros(x.shape[1])
        coef[keep] = np.linalg.lstsq(xc[:, keep], y - y.mean(), rcond=None)[0]
        out[CONTINUOUS[j]] = {INPUTS[i]: float(coef[i]) for i in range(len(INPUTS))}
    return out
