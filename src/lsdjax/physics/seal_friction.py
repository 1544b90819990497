"""Reset-integral friction with stick, Stribeck slip and pressure-dependent rate.

Paper section 3.2.5, eqs (31)-(34) (modified Reset Integral Friction Model);
the same law, eq (33), serves the footpad-ground friction (see
:mod:`lsdjax.physics.ground`).

State ``s_r`` (m).  Sharp model, with ``v`` the relative velocity:

* eq (31): slip when ``v s_r > 0`` and ``|s_r| >= s_r0``: ``ds_r/dt = 0``;
* eq (32): stick otherwise: ``ds_r/dt = v``;
* eq (33) (reconstructed from the garbled text)::

      F = K_r (1 + a_r) s_r + C_r ds_r/dt                          |s_r| <  s_r0
      F = K_r (1 + a_r exp(-|v| / b_strib)) s_r0 sign(s_r)          |s_r| >= s_r0

  continuous at the threshold when ``v -> 0`` (static level ``(1 + a_r) K_r s_r0``,
  dynamic level ``K_r s_r0``: the Stribeck drop);
* eq (34) (reconstructed): ``K_r = K_r0 + C_K (P_ref - Patm)`` with the
  chamber-1 pressure as reference, so ``K_r0`` is the rate at Patm as the text says.

Smooth model (addition): the two conditions of eq (31) become logistic steps of
widths ``w_s`` (displacement) and ``w_v`` (velocity); the force blends the two
branches of eq (33) with the displacement step.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import smooth


def spring_rate_N_m(friction_rate_N_m, friction_rate_slope_N_m_Pa, reference_pressure_Pa, atmospheric_pressure_Pa):
    """Eq (34) (reconstructed): ``K_r = K_r0 + C_K (P_ref - Patm)``."""
    return friction_rate_N_m + friction_rate_slope_N_m_Pa * (reference_pressure_Pa - atmospheric_pressure_Pa)


def slip_weight(state_m, threshold_m, displacement_width_m):
    """Smooth indicator of ``|s_r| >= s_r0`` (1 in slip)."""
    return smooth.step(jnp.abs(state_m) - threshold_m, displacement_width_m)


def state_rate(state_m, velocity_m_s, threshold_m, displacement_width_m, velocity_width_m_s):
    """Eqs (31)-(32): ``ds_r/dt``, smooth in both switching conditions."""
    beyond = slip_weight(state_m, threshold_m, displacement_width_m)
    outward = smooth.step(velocity_m_s * smooth.sign(state_m, displacement_width_m), velocity_width_m_s)
    return velocity_m_s * (1.0 - beyond * outward)


def force_N(state_m, velocity_m_s, state_rate_m_s, spring_rate, stick_increase, stick_damping_N_s_m, stribeck_velocity_m_s, threshold_m, displacement_width_m, velocity_width_m_s):
    """Eq (33): friction force, positive along positive ``s_r`` (opposes the motion)."""
    beyond = slip_weight(state_m, threshold_m, displacement_width_m)
    stick = spring_rate * (1.0 + stick_increase) * state_m + stick_damping_N_s_m * state_rate_m_s
    speed = smooth.abs_(velocity_m_s, velocity_width_m_s)
    slip = spring_rate * (1.0 + stick_increase * jnp.exp(-speed / stribeck_velocity_m_s)) * threshold_m * smooth.sign(
        state_m, displacement_width_m
    )
    return (1.0 - beyond) * stick + beyond * slip


# ----------------------------------------------------------------------------- effects
from ._effect import Effect  # noqa: E402


class ResetIntegralSealFriction(Effect):
    """Piston/rod seal friction, eqs (31)-(34), on the damper's relative velocity."""

    name = "seal_friction"
    equations = "31-34"
    ports = ("damper_force_N",)
    state_names = ("friction_state_m",)

    def __call__(self, ctx, state, params):
        d, c, w = params.damper, params.constants, params.smoothing
        s, v = state[0], ctx["velocity_m_s"]
        rate = state_rate(s, v, d.friction_threshold_m, w.friction_displacement_width_m, w.friction_velocity_width_m_s)
        k = spring_rate_N_m(d.friction_rate_N_m, d.friction_rate_slope_N_m_Pa, ctx["p1_Pa"], c.atmospheric_pressure_Pa)
        f = force_N(
            s, v, rate, k, c.friction_stick_increase, d.stick_damping_N_s_m, c.stribeck_velocity_m_s,
            d.friction_threshold_m, w.friction_displacement_width_m, w.friction_velocity_width_m_s,
        )
        return {"damper_force_N": f, "friction_force_N": f}, rate[None]
