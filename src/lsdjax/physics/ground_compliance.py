"""Compliant ground (a candidate missing effect).

Addition.  The paper's ground law (eq 36, ``F_n = K_g delta^e + ...``) with a rigid-pad
stiffness ``K_g``; a test pad that is softer (rubber mat, sand, a flexible platform) scales
the stiffness by ``kappa``.  Written as a change of the penetration the law sees,
``delta' = lambda delta`` with ``lambda = kappa^(1/e)``, so the spring term becomes
``kappa K_g delta^e`` (the damping term scales by ``lambda``).  ``kappa = 1`` is the paper's
ground exactly.

Signature (measured, 0.10 m drop, ``kappa = 0.02``): drops only; the touchdown spike of the
body acceleration falls to a quarter (18 against 71 m/s^2), the strut load starts 1 ms later,
the peak force is 1 % higher; every leg and both conditions.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from ._effect import Effect, parameter


class CompliantGround(Effect):
    """Ground stiffness factor ``kappa`` (1: the paper's ground)."""

    stiffness_factor: jnp.ndarray = parameter(1.0)

    name: ClassVar[str] = "compliant_ground"
    equations: ClassVar[str] = "addition (scales eq 36)"
    ports: ClassVar[tuple[str, ...]] = ("penetration_m", "penetration_rate_m_s")
    parameters: ClassVar[dict] = {"stiffness_factor": (1.0e-3, 1.0, 1.0, "-")}
    signature: ClassVar[str] = "drops only; touchdown acceleration spike much lower, strut load starts later, every leg"

    def modify(self, ctx, state, params):
        lam = self.stiffness_factor ** (1.0 / params.vehicle.ground_exponent) - 1.0
        return {"penetration_m": lam * ctx["penetration_m"], "penetration_rate_m_s": lam * ctx["penetration_rate_m_s"]}
