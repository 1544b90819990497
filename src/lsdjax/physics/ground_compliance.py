"""Compliant ground (a candidate missing effect): a softer pad with its own damping and exponent.

Addition.  The paper's ground law (eq 36, ``F_n = K_g delta^e + C_gmax ramp(delta) d delta/dt``)
with a rigid-pad stiffness ``K_g``.  A test pad that is softer (rubber mat, sand, a flexible or
wet platform) has its own stiffness, its own damping and its own exponent, so the family has
three parameters, all neutral at the paper's ground:

* ``stiffness_factor`` ``kappa``: the spring term becomes ``kappa K_g delta^e``;
* ``damping_factor`` ``d``: the contact damping term is multiplied by ``d`` on top of what the
  stiffness change gives it (``d = 1``: the damping scales with the penetration the law sees,
  ``lambda = kappa^(1/e)``, as in this family's one-parameter form);
* ``exponent_ratio`` ``r``: the spring term's exponent becomes ``r e``, about a reference depth
  ``delta_0 = 1 mm`` (the rigid pad's penetration under a few kN) at which ``kappa`` keeps its meaning.

Written as a change of the penetration and penetration rate the law sees (both are this
effect's input ports, so ground friction sees the changed normal force too)::

    delta'      = lambda delta_0 (delta_+ / delta_0)^r + (delta - delta_+),   lambda = kappa^(1/e)
    d delta'/dt = lambda d (d delta/dt)

``delta_+`` is the smooth positive part of the penetration (the contact switch's width), so out
of contact the ground is untouched.  ``kappa = d = r = 1`` is the paper's ground exactly (to
rounding of the positive part: ``delta' = delta``).  The rate is scaled, not differentiated
through the power law: ``d`` absorbs the difference, which is what a fitted damping is for.

Signature (measured, 0.10 m drop, ``kappa = 0.02``): drops only; the touchdown spike of the
body acceleration falls to a quarter (18 against 71 m/s^2), the strut load starts 1 ms later,
the peak force is 1 % higher; every leg and both conditions.  A more damped ground (``d`` > 1)
cuts the spike and adds a force at touchdown in phase with the footpad's speed.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from . import smooth
from ._effect import Effect, parameter

REFERENCE_DEPTH_M = 1.0e-3  # where the exponent change leaves the stiffness factor's meaning unchanged


class CompliantGround(Effect):
    """Ground stiffness factor ``kappa``, damping factor ``d`` and exponent ratio ``r`` (all 1: the paper's ground)."""

    stiffness_factor: jnp.ndarray = parameter(1.0)
    damping_factor: jnp.ndarray = parameter(1.0)
    exponent_ratio: jnp.ndarray = parameter(1.0)

    name: ClassVar[str] = "compliant_ground"
    equations: ClassVar[str] = "addition (changes eq 36)"
    ports: ClassVar[tuple[str, ...]] = ("penetration_m", "penetration_rate_m_s")
    parameters: ClassVar[dict] = {
        "stiffness_factor": (1.0e-3, 1.0, 1.0, "-"),
        "damping_factor": (0.05, 50.0, 1.0, "-"),
        "exponent_ratio": (0.5, 2.0, 1.0, "-"),
    }
    signature: ClassVar[str] = ("drops only; touchdown acceleration spike much lower, strut load starts later, "
                                "every leg; a damped ground adds a touchdown force in phase with the footpad speed")

    def modify(self, ctx, state, params):
        lam = self.stiffness_factor ** (1.0 / params.vehicle.ground_exponent)
        depth = ctx["penetration_m"]
        pos = smooth.positive_part(depth, params.smoothing.contact_width_m)
        # floored inside the power: far out of contact the positive part underflows to 0, whose power has no derivative
        ratio = jnp.maximum(pos / REFERENCE_DEPTH_M, 1.0e-30)
        seen = lam * REFERENCE_DEPTH_M * ratio**self.exponent_ratio + (depth - pos)
        return {"penetration_m": seen - depth, "penetration_rate_m_s": (lam * self.damping_factor - 1.0) * ctx["penetration_rate_m_s"]}
