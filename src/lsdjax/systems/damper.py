"""The liquid spring damper as a vector field driven by a stroke and stroke rate.

Composes :mod:`lsdjax.physics`: chambers (eqs 7-10), fluid (16-25), orifice
(11-13), the cavitation slot (14-15) and the force effects (seal friction
31-34, end stops).  The hydraulic state is ``(P1, P2, V_v1, V_v2, Q)``; each
force effect carries its own states.

Used by the local damper model (stroke prescribed from a recording) and by the
3-DOF landing model (stroke from the geometry).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp

from ..physics import chambers, fluid, orifice
from ..physics import Effect, apply_effects, apply_modifiers
from ..physics.cavitation import EquilibriumVapor, vapor_per_liquid
from ..physics.end_stops import EndStops
from ..physics.seal_friction import ResetIntegralSealFriction

HYDRAULIC_STATES = ("p1_Pa", "p2_Pa", "vapor1_m3", "vapor2_m3", "flow_m3_s")
HYDRAULIC_SCALE = (1.0e6, 1.0e6, 1.0e-6, 1.0e-6, 1.0e-4)


class DamperModel(eqx.Module):
    """Which submodel fills each slot of the damper (PyBaMM-style options).

    ``cavitation``: :class:`EquilibriumVapor` or :class:`NoCavitation`;
    ``effects``: force effects evaluated in order, each contributing to the
    ``damper_force_N`` port (compression positive).
    """

    cavitation: Any = EquilibriumVapor()
    effects: tuple[Effect, ...] = (ResetIntegralSealFriction(), EndStops())

    def without(self, name: str) -> "DamperModel":
        """The same model with the named force effect removed."""
        return eqx.tree_at(lambda m: m.effects, self, tuple(e for e in self.effects if e.name != name))

    def initial_state(self, params, pressure_Pa=None):
        """Hydraulic and effect states at rest at full extension (Patm, no flow)."""
        c = params.constants
        p0 = c.atmospheric_pressure_Pa if pressure_Pa is None else pressure_Pa
        hyd = jnp.stack([p0, p0, jnp.zeros(()), jnp.zeros(()), jnp.zeros(())])
        ctx = {"stroke_m": jnp.zeros(()), "velocity_m_s": jnp.zeros(())}
        return hyd, {e.name: e.initial_state(params, ctx) for e in self.effects}


def max_stroke_m(params):
    """Stroke at which chamber 1 is empty: ``V01 / A_P1`` (90.1 mm for Table 1)."""
    c = params.constants
    a1, _ = chambers.piston_areas(c.cylinder_diameter_m, c.rod_diameter_m)
    return c.lower_chamber_volume_m3 / a1


def chamber_fluid(pressure_Pa, vapor_m3, volume_m3, params, polytropic_exponent, air_content_scale=1.0, viscosity_scale=1.0):
    """Fluid state of one chamber (eqs 23-25/30) at its pressure.

    ``air_content_scale`` and ``viscosity_scale`` (1: the paper's model) are the input
    ports through which candidate effects change the free air or the oil's viscosity.
    """
    d, c = params.damper, params.constants
    mu_liquid = c.liquid_viscosity_Pa_s * viscosity_scale
    kw = dict(
        air_content=d.air_content * air_content_scale, liquid_bulk_modulus_Pa=d.liquid_bulk_modulus_Pa,
        bulk_modulus_slope=d.bulk_modulus_slope, polytropic_exponent=polytropic_exponent,
        liquid_density_kg_m3=c.liquid_density_kg_m3, air_density_kg_m3=c.air_density_kg_m3,
        liquid_viscosity_Pa_s=mu_liquid, viscosity_air_coefficient=c.viscosity_air_coefficient,
        atmospheric_pressure_Pa=c.atmospheric_pressure_Pa,
    )
    state = fluid.fluid_state(pressure_Pa, **kw)
    vap = vapor_per_liquid(vapor_m3, volume_m3, state.liquid_volume, state.air_volume)
    mu = fluid.viscosity(state.liquid_volume, state.air_volume, vap, mu_liquid, c.viscosity_air_coefficient)
    return eqx.tree_at(lambda f: f.viscosity_Pa_s, state, mu)


def damper_rates(model: DamperModel, params, hyd, effect_states, stroke_m, velocity_m_s, polytropic_exponent,
                 series_compliance_m_N=0.0):
    """Time derivatives of the damper states and its outputs.

    Returns ``(d hyd/dt, d effect_states/dt, outputs)``; ``outputs`` holds the
    damper force (``damper_force_N``, compression positive) and the internal
    quantities (pressures, vapour volumes, flow, dissipation) for reporting.

    ``series_compliance_m_N`` (addition; 0 in the paper): a structural compliance ``c`` in
    series with the damper (the candidate :mod:`lsdjax.physics.strut_compliance`).  The
    strut then shortens by ``stroke_m`` while the damper strokes ``s_d = stroke_m - c F_p``
    (``F_p`` the hydraulic force, from the pressure states).  Its rate follows exactly from
    the pressure equations, which are linear in the damper velocity,
    ``dF_p/dt = a + b v_d``, so ``v_d = (velocity_m_s - c a) / (1 + c b)``: the massless
    series spring needs no extra state and adds no fast mode (it softens the fluid's).
    """
    c, w = params.constants, params.smoothing
    a1, a2 = chambers.piston_areas(c.cylinder_diameter_m, c.rod_diameter_m)
    p1 = jnp.maximum(hyd[0], w.minimum_pressure_Pa)
    p2 = jnp.maximum(hyd[1], w.minimum_pressure_Pa)
    vv1, vv2, q = hyd[2], hyd[3], hyd[4]
    pressure_force = chambers.pressure_force_N(p1, p2, a1, a2, c.atmospheric_pressure_Pa)
    stroke_d = stroke_m - series_compliance_m_N * pressure_force
    v1, v2, _, _ = chambers.chamber_volumes(stroke_d, 0.0, c.lower_chamber_volume_m3, c.upper_chamber_volume_m3, a1, a2)
    # input ports (defaults: the paper's model) that candidate effects may modify
    ctx = apply_modifiers(model.effects, {
        "stroke_m": stroke_d, "velocity_m_s": velocity_m_s, "p1_Pa": p1, "p2_Pa": p2, "v1_m3": v1, "v2_m3": v2, "flow_m3_s": q,
        "air_content_scale1": 1.0, "air_content_scale2": 1.0, "viscosity_scale": 1.0,
        "chamber_compliance1_m3_Pa": 0.0, "chamber_compliance2_m3_Pa": 0.0,
        "discharge_coefficient_scale": 1.0, "orifice_linear_resistance_Pa_s_m3": 0.0,
    }, effect_states, params)
    f1 = chamber_fluid(p1, vv1, v1, params, polytropic_exponent, ctx["air_content_scale1"], ctx["viscosity_scale"])
    f2 = chamber_fluid(p2, vv2, v2, params, polytropic_exponent, ctx["air_content_scale2"], ctx["viscosity_scale"])
    rho12 = 0.5 * (f1.density_kg_m3 + f2.density_kg_m3)
    mu = 0.5 * (f1.viscosity_Pa_s + f2.viscosity_Pa_s)
    loss = orifice.pressure_loss_Pa(
        q, rho12, mu, c.orifice_length_m, c.orifice_area_m2, params.damper.discharge_coefficient * ctx["discharge_coefficient_scale"],
        w.flow_width_m3_s, c.orifice_count,
    ) + ctx["orifice_linear_resistance_Pa_s_m3"] * q
    inertance = orifice.inertance_kg_m4(rho12, c.orifice_length_m, c.orifice_area_m2, c.contraction_coefficient)
    dq = orifice.flow_rate_derivative(p1 - p2, loss, inertance)
    cv1 = model.cavitation.compliance(p1, params)
    cv2 = model.cavitation.compliance(p2, params)
    comp1 = (v1 - vv1) / f1.bulk_modulus_Pa + cv1 + ctx["chamber_compliance1_m3_Pa"]
    comp2 = (v2 - vv2) / f2.bulk_modulus_Pa + cv2 + ctx["chamber_compliance2_m3_Pa"]
    rate_a = a1 * (-rho12 * q / f1.density_kg_m3) / comp1 - a2 * (rho12 * q / f2.density_kg_m3) / comp2
    rate_b = a1 * a1 / comp1 + a2 * a2 / comp2
    vel_d = (velocity_m_s - series_compliance_m_N * rate_a) / (1.0 + series_compliance_m_N * rate_b)
    _, _, dv1, dv2 = chambers.chamber_volumes(stroke_d, vel_d, c.lower_chamber_volume_m3, c.upper_chamber_volume_m3, a1, a2)
    dp1, dvv1 = chambers.pressure_rate(v1, dv1, vv1, -rho12 * q, f1.density_kg_m3, f1.bulk_modulus_Pa, cv1, ctx["chamber_compliance1_m3_Pa"])
    dp2, dvv2 = chambers.pressure_rate(v2, dv2, vv2, rho12 * q, f2.density_kg_m3, f2.bulk_modulus_Pa, cv2, ctx["chamber_compliance2_m3_Pa"])
    ctx.update({
        "velocity_m_s": vel_d,
        "max_stroke_m": c.lower_chamber_volume_m3 / a1, "damper_force_N": pressure_force,
        "orifice_dissipation_W": q * loss, "viscosity_Pa_s": mu, "density_kg_m3": rho12,
    })
    ctx, d_effects = apply_effects(model.effects, ctx, effect_states, params)
    dhyd = jnp.stack([dp1, dp2, dvv1, dvv2, dq])
    outputs = {
        "damper_force_N": ctx["damper_force_N"],
        "pressure_force_N": pressure_force,
        "friction_force_N": ctx.get("friction_force_N", jnp.zeros(())),
        "p1_Pa": p1, "p2_Pa": p2, "vapor1_m3": vv1, "vapor2_m3": vv2, "flow_m3_s": q,
        "orifice_dissipation_W": q * loss,
        "mass1_kg": f1.density_kg_m3 * (v1 - vv1), "mass2_kg": f2.density_kg_m3 * (v2 - vv2),
        "damper_stroke_m": stroke_d, "damper_velocity_m_s": vel_d,
    }
    return dhyd, d_effects, outputs
