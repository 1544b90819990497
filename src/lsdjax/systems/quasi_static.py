"""The quasi-static damper test (section 4.3): 0 -> 38 mm -> 0 at 0.2 mm/s, two cycles.

Reduced form (justified at this speed, checked against the full local damper
model in ``tests/test_quasi_static.py``): at 0.2 mm/s the orifice flow is about
3.6e-7 m^3/s, its pressure loss below 1 Pa and its inertance negligible, so
both chambers share one pressure ``P`` and the fluid mass of the damper is
conserved.  ``P`` is then algebraic in the stroke (eqs 9, 19-20, isothermal
air, ``n = 1.0`` per assumption 5)::

    V01 + V02 - (A_P1 - A_P2) s_p = N (V_liq(P) + V_air(P)),   N = (V01 + V02)(1 - x_a)

solved by Newton's method (implicitly differentiated).  An effect that adds chamber
compliance (the cylinder wall, :mod:`lsdjax.physics.wall_compliance`; an addition) adds the
volume ``C (P - Patm)`` to the left side.  Only the seal-friction state remains an ODE,
driven by the machine's constant-speed triangle wave.
The axial force is ``F = A_rod (P - Patm) + F_f`` (compression positive).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ..physics import chambers, fluid
from ..physics import apply_effects, apply_modifiers
from .damper import DamperModel

QS_SPEED_M_S = 2.0e-4
QS_AMPLITUDE_M = 0.038
QS_CYCLES = 2
QS_SAMPLE_RATE_HZ = 30.0


def qs_pressure_Pa(stroke_m, params, polytropic_exponent=None, iterations=40, chamber_compliance_m3_Pa=0.0):
    """Common chamber pressure at a quasi-static stroke (mass conservation, Newton).

    ``chamber_compliance_m3_Pa`` (addition; 0 in the paper): the chambers' total elastic
    compliance ``C`` (the ``chamber_compliance{1,2}_m3_Pa`` input ports, e.g. the cylinder wall
    of :mod:`lsdjax.physics.wall_compliance`), constant along the stroke, which adds the volume
    ``C (P - Patm)`` to the rigid chambers'.  That is the full model's eq (10) with the extra
    compliance integrated at one common pressure: exact when ``C`` does not depend on the
    stroke, as the wall's total does (its wetted bore length ``V1/A_P1 + V2/A_P2`` is constant).
    """
    d, c = params.damper, params.constants
    n = c.polytropic_exponent_quasi_static if polytropic_exponent is None else polytropic_exponent
    a1, a2 = chambers.piston_areas(c.cylinder_diameter_m, c.rod_diameter_m)
    total = c.lower_chamber_volume_m3 + c.upper_chamber_volume_m3
    target = (total - (a1 - a2) * stroke_m) / (total * (1.0 - d.air_content))  # per unit liquid volume at Patm (conserved)
    rigid = isinstance(chamber_compliance_m3_Pa, float) and chamber_compliance_m3_Pa == 0.0  # the paper's model, bit for bit

    def g(p, d, comp):
        v = fluid.liquid_volume(p, d.liquid_bulk_modulus_Pa, d.bulk_modulus_slope, c.atmospheric_pressure_Pa)
        a = fluid.air_volume(p, d.air_content, n, c.atmospheric_pressure_Pa)
        if rigid:
            return v + a - target
        return v + a - target - comp * (p - c.atmospheric_pressure_Pa) / (total * (1.0 - d.air_content))

    d_fixed, comp_fixed = jax.lax.stop_gradient((d, chamber_compliance_m3_Pa))
    slope = jax.grad(lambda q: jnp.sum(g(q, d_fixed, comp_fixed)))  # g is elementwise in p

    def newton(p, _):
        return jnp.maximum(p - g(p, d_fixed, comp_fixed) / slope(p), 0.5 * p), None

    p0 = jnp.full(jnp.shape(stroke_m), c.atmospheric_pressure_Pa) * jnp.ones_like(target)
    p_star, _ = jax.lax.scan(newton, jax.lax.stop_gradient(p0), None, length=iterations)
    p_star = jax.lax.stop_gradient(p_star)
    # one differentiable Newton step at the converged root gives the implicit-function gradient
    return p_star - g(p_star, d, chamber_compliance_m3_Pa) / slope(p_star)


def triangle_stroke(t, speed_m_s=QS_SPEED_M_S, amplitude_m=QS_AMPLITUDE_M):
    """Machine motion: stroke and velocity of a 0 -> amplitude -> 0 triangle wave."""
    half = amplitude_m / speed_m_s
    phase = jnp.mod(t, 2.0 * half)
    up = phase < half
    s = jnp.where(up, speed_m_s * phase, speed_m_s * (2.0 * half - phase))
    return s, jnp.where(up, speed_m_s, -speed_m_s)


class QuasiStatic(eqx.Module):
    """Reduced quasi-static test: friction states as ODEs, pressure algebraic."""

    model: DamperModel = DamperModel()
    speed_m_s: float = QS_SPEED_M_S
    amplitude_m: float = QS_AMPLITUDE_M

    # the ports this reduced form evaluates: the chambers' compliances, and forces added to the damper's
    COMPLIANCE_PORTS = ("chamber_compliance1_m3_Pa", "chamber_compliance2_m3_Pa")
    EVALUATED_PORTS = COMPLIANCE_PORTS + ("damper_force_N", "friction_force_N")

    @classmethod
    def evaluates(cls, effect) -> bool:
        """Whether ``effect`` changes this reduced model's force (addition): it contributes to a force port or a
        chamber compliance.  Input ports on the air content, viscosity or orifice act on nothing here
        (:meth:`chamber_compliance_m3_Pa`), so such an effect's quasi-static prediction is the paper's."""
        return any(port in cls.EVALUATED_PORTS for port in effect.ports)

    def jump_times(self, cycles=QS_CYCLES):
        half = self.amplitude_m / self.speed_m_s
        return [half * k for k in range(1, 2 * cycles)]

    def initial_state(self, params):
        _, eff = self.model.initial_state(params)
        return {"effects": eff}

    def scale(self, params):
        return {"effects": {e.name: e.scale() for e in self.model.effects}}

    def chamber_compliance_m3_Pa(self, stroke_m, velocity_m_s, y, params):
        """Total of the effects' chamber-compliance input ports (0 for the paper's model).

        Addition.  The ports are evaluated at the rigid-chamber pressure, so only compliances that
        do not depend on the pressure (the cylinder wall's) are exact here; the other input ports
        (air content, viscosity, discharge coefficient, orifice resistance) act on nothing in this
        reduced form, whose orifice loss is below 1 Pa and whose air content is the nominal one.
        """
        if not any(port in self.COMPLIANCE_PORTS for e in self.model.effects for port in e.ports):
            return 0.0  # the paper's model: no extra work in the vector field
        c = params.constants
        a1, a2 = chambers.piston_areas(c.cylinder_diameter_m, c.rod_diameter_m)
        p = qs_pressure_Pa(stroke_m, params)
        v1, v2, _, _ = chambers.chamber_volumes(stroke_m, 0.0, c.lower_chamber_volume_m3, c.upper_chamber_volume_m3, a1, a2)
        ctx = apply_modifiers(self.model.effects, {
            "stroke_m": stroke_m, "velocity_m_s": velocity_m_s, "p1_Pa": p, "p2_Pa": p, "v1_m3": v1, "v2_m3": v2,
            "flow_m3_s": (a1 - a2) * velocity_m_s, "air_content_scale1": 1.0, "air_content_scale2": 1.0, "viscosity_scale": 1.0,
            "chamber_compliance1_m3_Pa": 0.0, "chamber_compliance2_m3_Pa": 0.0,
            "discharge_coefficient_scale": 1.0, "orifice_linear_resistance_Pa_s_m3": 0.0,
        }, y["effects"], params)
        return ctx["chamber_compliance1_m3_Pa"] + ctx["chamber_compliance2_m3_Pa"]

    def rates(self, t, y, params):
        c = params.constants
        s, v = triangle_stroke(t, self.speed_m_s, self.amplitude_m)
        a1, a2 = chambers.piston_areas(c.cylinder_diameter_m, c.rod_diameter_m)
        comp = self.chamber_compliance_m3_Pa(s, v, y, params)
        p = qs_pressure_Pa(s, params, chamber_compliance_m3_Pa=comp)
        pressure_force = (a1 - a2) * (p - c.atmospheric_pressure_Pa)
        ctx = {"stroke_m": s, "velocity_m_s": v, "p1_Pa": p, "p2_Pa": p, "max_stroke_m": c.lower_chamber_volume_m3 / a1,
               "damper_force_N": pressure_force}
        ctx, d_eff = apply_effects(self.model.effects, ctx, y["effects"], params)
        out = {"stroke_m": s, "velocity_m_s": v, "p1_Pa": p, "damper_force_N": ctx["damper_force_N"],
               "pressure_force_N": pressure_force, "friction_force_N": ctx.get("friction_force_N", jnp.zeros(()))}
        return {"effects": d_eff}, out
