"""The 3-DOF landing model of the paper (section 3.1, eqs 1-6, 38-39).

Upper mass ``m_u`` (a quarter of the vehicle) moves vertically; the lower mass
``m_d`` (footpad) moves vertically and horizontally; the main strut (the
damper) and the auxiliary strut join them.  The state is eq (39):
``x_m = (y_c, v_c, x_f, v_xf, y_f, v_yf)``, the damper's hydraulic states
``(P1, P2, V_v1, V_v2, Q)``, and the friction states of the effects
(``s_r`` seal, ``s_rf`` ground): 13 in all, plus the states of any added effect.

Effects see the system through ports: *input* ports (strokes and their rates,
penetration, the body's position and velocity, the upper mass) that
:meth:`Effect.modify` may change before the forces are computed, and *force*
ports (``aux_force_N``, ``ground_normal_N``, ``ground_tangential_N``,
``body_force_N``) that :meth:`Effect.__call__` adds to; ``main_series_compliance_m_N``
is a structural compliance in series with the damper (see :func:`damper_rates`).  The
recorded stroke (``stroke_m``) is the damper's own stroke, after any modifier; the
geometric shortening of the strut is ``main_shortening_m``.

Equations of motion (eqs 1 and 3, reconstructed; axial forces ``T`` tension
positive, as in the recordings)::

    m_u dv_c/dt  = -T_h sin(alpha) - T_a sin(beta) - m_u g
    m_d dv_xf/dt = -T_h cos(alpha) - T_a cos(beta) + F_t
    m_d dv_yf/dt =  T_h sin(alpha) + T_a sin(beta) + F_n - m_d g

with ``T_h = -F_damper`` and ``T_a = -F_aux`` (the effects return compression
positive forces).  A strut in tension pulls the footpad towards its body joint
and the body towards the footpad.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from ..physics import geometry
from ..physics import Effect, apply_effects, apply_modifiers
from ..physics.aux_strut import AuxStrut
from ..physics.ground import GroundContact, GroundFriction
from .damper import HYDRAULIC_SCALE, DamperModel, damper_rates

MECHANICAL_STATES = ("yc_m", "vc_m_s", "xf_m", "vxf_m_s", "yf_m", "vyf_m_s")


class Landing(eqx.Module):
    """The 3-DOF drop: vehicle released at rest, footpad ``drop_height_m`` above ground."""

    damper: DamperModel = DamperModel()
    effects: tuple[Effect, ...] = (AuxStrut(), GroundContact(), GroundFriction())

    def initial_state(self, params, drop_height_m, velocity_m_s=0.0):
        """At rest at full extension, footpad ``drop_height_m`` above ground, moving down at ``velocity_m_s``
        (0: released from rest, as in the drop tests; > 0: the last instant of a free fall, for sweeps)."""
        v = params.vehicle
        xf, yf_rel = geometry.footpad_position(
            v.main_attach_depth_m, v.main_attach_offset_m, v.aux_attach_depth_m, v.aux_attach_offset_m,
            v.main_strut_length_m, v.aux_strut_length_m,
        )
        h = jnp.asarray(drop_height_m, dtype=jnp.float64)
        zero = jnp.zeros(())
        vel = -jnp.asarray(velocity_m_s, dtype=jnp.float64)
        mech = jnp.stack([h - yf_rel, vel, xf, zero, h, vel])
        hyd, deff = self.damper.initial_state(params)
        ctx = {"body_y_m": mech[0], "body_v_m_s": mech[1]}
        eff = {e.name: e.initial_state(params, ctx) for e in self.effects}
        return {"mech": mech, "hyd": hyd, "effects": {**deff, **eff}}

    def scale(self, params, drop_height_m=0.0):
        return {
            "mech": jnp.ones(6),
            "hyd": jnp.asarray(HYDRAULIC_SCALE),
            "effects": {e.name: e.scale() for e in (*self.damper.effects, *self.effects)},
        }

    def rates(self, t, y, params):
        v = params.vehicle
        yc, vc, xf, vxf, yf, vyf = (y["mech"][i] for i in range(6))
        main = geometry.strut_kinematics(yc, vc, xf, vxf, yf, vyf, v.main_attach_offset_m, v.main_attach_depth_m, v.main_strut_length_m)
        aux = geometry.strut_kinematics(yc, vc, xf, vxf, yf, vyf, v.aux_attach_offset_m, v.aux_attach_depth_m, v.aux_strut_length_m)
        eff_states = y["effects"]
        # input ports: what the geometry gives, before any effect modifies it (joint freeplay, strut
        # compliance, compliant ground, a flexible body's modal mass); each port is additive
        ctx = {
            "main_stroke_m": main.stroke_m, "main_velocity_m_s": main.velocity_m_s,
            "aux_stroke_m": aux.stroke_m, "aux_velocity_m_s": aux.velocity_m_s,
            "penetration_m": -yf, "penetration_rate_m_s": -vyf, "footpad_vx_m_s": vxf, "footpad_x_m": xf,
            "body_y_m": yc, "body_v_m_s": vc, "upper_mass_kg": v.upper_mass_kg,
            "main_shortening_m": main.stroke_m, "main_shortening_rate_m_s": main.velocity_m_s,
            "main_series_compliance_m_N": jnp.zeros(()),
        }
        ctx = apply_modifiers(self.effects, ctx, eff_states, params)
        dhyd, d_eff, out = damper_rates(
            self.damper, params, y["hyd"], {e.name: eff_states[e.name] for e in self.damper.effects},
            ctx["main_stroke_m"], ctx["main_velocity_m_s"], params.constants.polytropic_exponent_dynamic,
            ctx["main_series_compliance_m_N"],
        )
        ctx.update({
            "main_force_N": out["damper_force_N"],
            "aux_force_N": jnp.zeros(()), "ground_normal_N": jnp.zeros(()), "ground_tangential_N": jnp.zeros(()),
            "body_force_N": jnp.zeros(()), "accel_participation": jnp.zeros(()), "accel_modal_m_s2": jnp.zeros(()),
        })
        ctx, d_land = apply_effects(self.effects, ctx, eff_states, params)
        d_eff = {**d_eff, **d_land}
        t_main = -out["damper_force_N"]
        t_aux = -ctx["aux_force_N"]
        sa, ca = jnp.sin(main.angle_rad), jnp.cos(main.angle_rad)
        sb, cb = jnp.sin(aux.angle_rad), jnp.cos(aux.angle_rad)
        g = v.gravity_m_s2
        ac = (-t_main * sa - t_aux * sb + ctx["body_force_N"]) / ctx["upper_mass_kg"] - g
        axf = (-t_main * ca - t_aux * cb + ctx["ground_tangential_N"]) / v.lower_mass_kg
        ayf = (t_main * sa + t_aux * sb + ctx["ground_normal_N"]) / v.lower_mass_kg - g
        dmech = jnp.stack([vc, ac, vxf, axf, vyf, ayf])
        out = dict(
            out,
            stroke_m=out["damper_stroke_m"], velocity_m_s=out["damper_velocity_m_s"], main_shortening_m=main.stroke_m,
            main_force_N=t_main, aux_force_N=t_aux, aux_stroke_m=aux.stroke_m,
            # what the accelerometer reads: the rigid part's acceleration, or part of a mode's where it sits on one
            accel_m_s2=(1.0 - ctx["accel_participation"]) * ac + ctx["accel_modal_m_s2"], ground_normal_N=ctx["ground_normal_N"], ground_tangential_N=ctx["ground_tangential_N"],
            main_angle_rad=main.angle_rad, aux_angle_rad=aux.angle_rad,
            yc_m=yc, vc_m_s=vc, xf_m=xf, yf_m=yf,
        )
        return {"mech": dmech, "hyd": dhyd, "effects": d_eff}, out
