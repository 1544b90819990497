"""The sweep's samples: damper parameters from a fitted dispersion, landing conditions from ranges.

Drawn with numpy's PCG64 from one seed, before and independently of the blocks, devices and
processes that later simulate them, so a seed names the same samples on any hardware.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._options import OptionError

# The identified damper parameters that are spread; the others stay at the mean set.
SPREAD_PARAMS = ("air_content", "liquid_bulk_modulus_Pa", "bulk_modulus_slope", "friction_rate_N_m",
                 "friction_rate_slope_N_m_Pa", "friction_threshold_m", "stick_damping_N_s_m", "discharge_coefficient")
INPUTS = SPREAD_PARAMS + ("velocity_m_s", "upper_mass_kg")  # every sampled input, in the order of the sensitivity tables


@dataclasses.dataclass(frozen=True)
class Samples:
    """Sampled inputs, one row per sample (numpy float64 arrays of length ``n``)."""

    damper: dict  # SPREAD_PARAMS name -> (n,)
    velocity_m_s: np.ndarray  # touchdown velocity
    upper_mass_kg: np.ndarray  # upper (quarter-vehicle) mass

    def row(self, i: int) -> dict[str, float]:
        """Sample ``i``'s inputs, ``{name: value}`` in the order of :data:`INPUTS`."""
        return {**{k: float(v[i]) for k, v in self.damper.items()}, "velocity_m_s": float(self.velocity_m_s[i]),
                "upper_mass_kg": float(self.upper_mass_kg[i])}


def draw_samples(pset, n: int, seed: int, velocity, mass, dispersion: str = "covariance", height=None) -> Samples:
    """Draw ``n`` samples (deterministic in ``seed``; independent of batch size and devices).

    ``dispersion="covariance"`` draws the :data:`SPREAD_PARAMS` from a multivariate normal in log
    space with the across-damper covariance of ``pset.dampers`` (needs two or more dampers);
    ``"std_error"`` draws each independently with its relative standard error averaged over the
    dampers.  The discharge coefficient is clipped to [0.05, 0.999].  ``velocity`` and ``mass``
    are uniform ranges ``(lo, hi)`` [m/s], [kg]; ``height`` (lo, hi) [m], if given, replaces
    ``velocity``: the free-fall drop height is uniform and the touchdown velocity is
    ``sqrt(2 g h)`` with the parameter set's gravity.  Raises :class:`OptionError` (option
    ``dispersion``) when the parameter set cannot give the chosen dispersion.
    """
    from ..params import IDENTIFIED

    rng = np.random.Generator(np.random.PCG64(seed))
    mean = {k: float(getattr(pset.mean, k)) for k in IDENTIFIED}
    logs = np.log(np.array([mean[k] for k in SPREAD_PARAMS]))
    if dispersion == "covariance":
        if len(pset.dampers) < 2:
            raise OptionError("dispersion", dispersion, f"{pset.source or 'the parameter set'} has {len(pset.dampers)} [damper.N] "
                              "table(s); the covariance needs at least two (use {std_error})")
        x = np.log(np.array([[float(getattr(d, k)) for k in SPREAD_PARAMS] for d in pset.dampers.values()]))
        cov = np.cov(x, rowvar=False)
        z = rng.multivariate_normal(np.zeros(len(SPREAD_PARAMS)), cov, size=n, method="eigh")
    elif dispersion == "std_error":
        rel = np.array([np.mean([pset.std_error.get(d, {}).get(k, 0.0) for d in pset.dampers]) / mean[k] if pset.dampers else 0.0
                        for k in SPREAD_PARAMS])
        if not np.any(rel > 0):
            raise OptionError("dispersion", dispersion, f"{pset.source or 'the parameter set'} has no standard errors "
                              "([damper.N.std_error] tables)")
        z = rng.standard_normal((n, len(SPREAD_PARAMS))) * rel
    else:
        raise OptionError("dispersion", dispersion, "choose covariance or std_error")
    vals = np.exp(logs[None, :] + z)
    vals[:, SPREAD_PARAMS.index("discharge_coefficient")] = np.clip(vals[:, SPREAD_PARAMS.index("discharge_coefficient")], 0.05, 0.999)
    damper = {k: vals[:, i] for i, k in enumerate(SPREAD_PARAMS)}
    if height is not None:
        g = float(pset.parameters("mean").vehicle.gravity_m_s2)
        v = np.sqrt(2.0 * g * rng.uniform(height[0], height[1], size=n))
    else:
        v = rng.uniform(velocity[0], velocity[1], size=n)
    m = rng.uniform(mass[0], mass[1], size=n)
    return Samples(damper, v, m)
