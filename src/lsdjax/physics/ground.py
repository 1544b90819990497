"""Footpad-ground contact: nonlinear spring, ramped damping, reset-integral friction.

Paper section 3.4, eqs (36)-(37), friction law eq (33).

* eq (36): ``F_n = K_g delta^e_n + C_gmax ramp(delta) d delta/dt`` for
  ``delta > 0`` (penetration), else 0; ``ramp`` rises from 0 to 1 over
  ``delta in [0, pen]``.  Smooth: ``delta`` enters through a softplus of width
  ``w_delta``, the ramp is a smooth saturation (exactly 0 at zero depth), and
  ``F_n`` is kept non-negative by the C1 ramp of width ``w_F`` (an addition: the
  ground cannot pull the footpad; exactly 0 out of contact, exact above ``w_F``).
* eq (37) (reconstructed): the friction spring rate ``K_r = mu_c F_n / s_r0,g``,
  so the slip force is ``mu_c F_n`` at speed and ``(1 + a_r) mu_c F_n`` at
  break-away.  The threshold ``s_r0,g`` and the stick damping of the ground
  contact are not given in the paper; they are parameters here (see configs).
  The stick damping is switched off out of contact (scaled by ``min(F_n / w_F, 1)``),
  so an airborne footpad feels no tangential force.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import smooth


def normal_force_N(penetration_m, penetration_rate_m_s, ground_stiffness, exponent, max_damping_N_s_m, ramp_depth_m, penetration_width_m, force_width_N):
    """Eq (36) with smooth switches; ``penetration = -y_f`` (ground at ``y = 0``)."""
    depth = smooth.positive_part(penetration_m, penetration_width_m)
    ramp = smooth.saturate(depth / ramp_depth_m, penetration_width_m / ramp_depth_m)
    raw = ground_stiffness * depth**exponent + max_damping_N_s_m * ramp * penetration_rate_m_s
    return smooth.ramp(raw, force_width_N)


def friction_spring_rate_N_m(friction_coefficient, normal_force, threshold_m):
    """Eq (37): ``K_r = mu_c F_n / s_r0,g``."""
    return friction_coefficient * normal_force / threshold_m


from ._effect import Effect  # noqa: E402
from . import seal_friction as _friction  # noqa: E402


class GroundContact(Effect):
    """Normal footpad-ground force, eq (36)."""

    name = "ground_contact"
    equations = "36"
    ports = ("ground_normal_N",)

    def __call__(self, ctx, state, params):
        v, w = params.vehicle, params.smoothing
        fn = normal_force_N(
            ctx["penetration_m"], ctx["penetration_rate_m_s"], v.ground_stiffness_N_m, v.ground_exponent,
            v.ground_max_damping_N_s_m, v.ground_ramp_depth_m, w.contact_width_m, w.contact_force_width_N,
        )
        return {"ground_normal_N": fn}, state


class GroundFriction(Effect):
    """Footpad-ground friction: reset-integral law of eq (33) with the rate of eq (37).

    Must come after :class:`GroundContact` (it reads ``ground_normal_N``).  The
    force on the footpad, ``ground_tangential_N``, opposes the footpad's
    horizontal motion.
    """

    name = "ground_friction"
    equations = "33, 37"
    ports = ("ground_tangential_N",)
    state_names = ("ground_friction_state_m",)

    def __call__(self, ctx, state, params):
        v, c, w = params.vehicle, params.constants, params.smoothing
        s, vel = state[0], ctx["footpad_vx_m_s"]
        s0 = v.ground_friction_threshold_m
        rate = _friction.state_rate(s, vel, s0, w.friction_displacement_width_m, w.friction_velocity_width_m_s)
        fn = ctx["ground_normal_N"]
        k = friction_spring_rate_N_m(v.ground_friction_coefficient, fn, s0)
        # the stick damping acts only in contact (exactly 0 when airborne, full above w_F)
        damping = v.ground_stick_damping_N_s_m * jnp.minimum(fn / w.contact_force_width_N, 1.0)
        f = _friction.force_N(
            s, vel, rate, k, c.friction_stick_increase, damping, c.stribeck_velocity_m_s,
            s0, w.friction_displacement_width_m, w.friction_velocity_width_m_s,
        )
        return {"ground_tangential_N": -f}, rate[None]
