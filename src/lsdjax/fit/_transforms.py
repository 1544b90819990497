"""The identified parameters' fit bounds, start vector and unconstrained coordinates.

Each identified parameter is optimised in an unconstrained coordinate ``u`` mapped to its
physical value inside the fit bounds :data:`BOUNDS` by :func:`lsdjax.optimize.to_physical`:
log-logistic for positive parameters spanning decades, logistic for the one that may be zero
(``C_K``).  Every ``u`` gives a physical value, so the optimiser cannot leave the physical range.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .. import optimize as O
from ..params import IDENTIFIED, DamperParams

# fit bounds: (low, high, kind); kind "log" or "lin"
BOUNDS: dict[str, tuple[float, float, str]] = {
    "air_content": (1.0e-5, 5.0e-2, "log"),
    "liquid_bulk_modulus_Pa": (2.0e8, 5.0e9, "log"),
    "bulk_modulus_slope": (1.0, 40.0, "log"),
    "friction_rate_N_m": (1.0e3, 1.0e8, "log"),
    "friction_rate_slope_N_m_Pa": (0.0, 5.0e-2, "lin"),
    "friction_threshold_m": (1.0e-6, 1.0e-2, "log"),
    "stick_damping_N_s_m": (1.0e-1, 1.0e5, "log"),
    "discharge_coefficient": (0.2, 1.0, "lin"),
}

# the paper's start vector (section 4.3): air content 0.15 % (Table 4 is in percent), Cd 0.7
PAPER_START = {
    "air_content": 1.5e-3, "liquid_bulk_modulus_Pa": 1.0e9, "bulk_modulus_slope": 10.0, "friction_rate_N_m": 3.0e5,
    "friction_rate_slope_N_m_Pa": 1.0e-2, "friction_threshold_m": 5.0e-4, "stick_damping_N_s_m": 100.0,
    "discharge_coefficient": 0.7,
}

QS_NAMES = IDENTIFIED[:7]
DROP_NAMES = ("discharge_coefficient",)


def to_physical(name: str, u):
    """The physical value of identified parameter ``name`` at unconstrained ``u``."""
    lo, hi, kind = BOUNDS[name]
    return O.to_physical(u, lo, hi, kind == "log")


def to_unconstrained(name: str, x):
    """The unconstrained coordinate of identified parameter ``name`` at physical ``x``."""
    lo, hi, kind = BOUNDS[name]
    return O.to_unconstrained(x, lo, hi, kind == "log")


def pack(d: DamperParams, names) -> jnp.ndarray:
    """Unconstrained vector of the named parameters of ``d`` (last axis)."""
    return jnp.stack([to_unconstrained(n, getattr(d, n)) for n in names], axis=-1)


def unpack(u, names, base: DamperParams) -> DamperParams:
    """``base`` with the named parameters replaced by the physical values of ``u``."""
    values = {f.name: getattr(base, f.name) for f in dataclasses.fields(DamperParams)}
    for i, n in enumerate(names):
        values[n] = to_physical(n, u[..., i])
    return DamperParams(**values)


def start(names, overrides=None) -> DamperParams:
    vals = dict(PAPER_START)
    vals.update(overrides or {})
    return DamperParams(**vals)


def perturbed_starts(names, n: int, seed: int, spread: float = 0.5) -> np.ndarray:
    """``n`` starts in unconstrained space: the paper's vector, then log-normal perturbations of it."""
    rng = np.random.Generator(np.random.PCG64(seed))
    base = np.asarray(pack(start(names), names))
    out = [base]
    for _ in range(n - 1):
        phys = {k: float(v) for k, v in PAPER_START.items()}
        for k in names:
            lo, hi, kind = BOUNDS[k]
            x = phys[k] * np.exp(spread * rng.standard_normal()) if kind == "log" or phys[k] > 0 else phys[k]
            phys[k] = float(np.clip(x, lo * 1.01 + 1e-30, hi * 0.99))
        out.append(np.asarray(pack(DamperParams(**phys), names)))
    return np.stack(out)
