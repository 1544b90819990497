"""Heating of the oil by the orifice dissipation, and the viscosity drop it causes (a candidate missing effect).

Addition (not in the paper).  The paper's oil is isothermal (Table 1, 25 C).  The power
the orifice dissipates, ``W = Q dP_f`` (the damper's ``orifice_dissipation_W``, eq (11)'s
loss times the flow, plus any linear resistance of other effects), heats the oil; with
the whole oil charge mixed and no heat lost to the walls over a drop::

    dT/dt = W / (m_oil c_p),     m_oil = rho_liq (V01 + V02)

and the liquid viscosity falls exponentially (Reynolds' law; near room temperature ``b`` is
about 0.01-0.02 1/K for silicone oils, 0.03-0.05 1/K for mineral oils)::

    mu_l(T) = mu_l exp(-b T)

The state is the temperature rise ``T`` (K, 0 at the start); the effect adds
``exp(-b T) - 1`` to the damper's ``viscosity_scale`` input port (the modify stage reads
the state, i.e. the temperature reached so far; the state is continuous, so this is
exact in the ODE).  ``c_p`` is a fixed field, not fitted (1900 J/(kg K), a mineral oil's;
a silicone oil's, ~1500 J/(kg K), would give a 25 % larger rise).  ``b = 0`` gives a
viscosity scale of exactly 1 (the paper's model); ``T`` still integrates the dissipation
then, but acts on nothing.  The bulk modulus and density are kept at 25 C (their
temperature coefficients, ~-0.5 %/K and ~-0.07 %/K, are a different effect), and the seal
friction's heat is not counted.

Size, with ``configs/paper.toml``: ``m_oil = 960 (1.77e-4 + 1.79e-6) = 0.172 kg`` (not 0.3 kg),
``m_oil c_p = 326 J/K``.  The simulated mean-damper drops dissipate 10 J (0.04 m) and 24 J
(0.10 m) in the orifice (the whole drop energy is only ``m_u g (h + stroke)`` ~ 25-50 J,
not hundreds of J), so ``T`` rises by 0.03-0.07 K per drop; with ``b = 0.1`` 1/K the
viscosity falls by < 1 %, and the viscous (laminar) part is < 1 % of the orifice loss in
the drops.  Over a series of drops without cooling the rises would add up (0.03 K per drop).

The damper applies the ``viscosity_scale`` input to the liquid viscosity of both chambers
(``lsdjax.systems.damper.chamber_fluid``), hence to the orifice's viscous loss.

Signature: expected to be nearly undetectable in single drops (a force change of order
1e-4 relative, late in the drop: 0.6 N of the 3.2 kN peak for the mean damper's 0.04 m
drop at ``b = 0.1`` 1/K, likely below the recordings' noise); in the quasi-static
test the dissipation, hence ``T``, is negligible.  A detection of this candidate in single
drops would point at a different viscous effect.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from ._effect import Effect, parameter

__all__ = ["OilHeating", "oil_mass_kg", "temperature_rate_K_s", "viscosity_factor"]


def oil_mass_kg(liquid_density_kg_m3, lower_chamber_volume_m3, upper_chamber_volume_m3):
    """Oil charge ``m_oil = rho_liq (V01 + V02)`` (kg).

    Addition (not in the paper).  Physics: both chambers at full extension, air neglected.
    Units: kg/m^3, m^3.  Signature: sets the heating rate of :func:`temperature_rate_K_s`.
    """
    return liquid_density_kg_m3 * (lower_chamber_volume_m3 + upper_chamber_volume_m3)


def temperature_rate_K_s(dissipation_W, oil_mass_kg_, heat_capacity_J_kgK):
    """Adiabatic heating of the mixed oil charge, ``dT/dt = W / (m_oil c_p)`` (K/s).

    Addition (not in the paper).  Physics: the orifice's dissipated power goes into the oil,
    no heat lost over a drop.  Units: W, kg, J/(kg K).  Signature: a temperature rise growing
    with the energy dissipated (0.03-0.07 K per paper drop), negligible in the quasi-static test.
    """
    return dissipation_W / (oil_mass_kg_ * heat_capacity_J_kgK)


def viscosity_factor(temperature_rise_K, viscosity_temperature_coefficient_per_K):
    """``mu(T) / mu(25 C) = exp(-b T)`` (dimensionless), Reynolds' exponential viscosity law.

    Addition (not in the paper).  Physics: oil viscosity falls with temperature.  Units: ``T``
    K, ``b`` 1/K.  Signature: lower laminar orifice loss late in a drop, nearly undetectable
    in single drops.
    """
    return jnp.exp(-viscosity_temperature_coefficient_per_K * temperature_rise_K)


class OilHeating(Effect):
    """Temperature rise ``T`` (K) of the oil from the orifice dissipation; viscosity ``x exp(-b T)``."""

    viscosity_temperature_coefficient_per_K: jnp.ndarray = parameter(0.0)
    heat_capacity_J_kgK: jnp.ndarray = parameter(1900.0)

    name: ClassVar[str] = "oil_heating"
    equations: ClassVar[str] = "addition (viscosity of eqs 11, 25)"
    ports: ClassVar[tuple[str, ...]] = ("viscosity_scale",)
    state_names: ClassVar[tuple[str, ...]] = ("oil_temperature_rise_K",)
    state_scales: ClassVar[tuple[float, ...]] = (0.1,)
    parameters: ClassVar[dict] = {"viscosity_temperature_coefficient_per_K": (0.0, 0.1, 0.0, "1/K")}
    signature: ClassVar[str] = ("nearly undetectable in single drops (0.03-0.07 K rise, laminar loss < 1 % of the orifice "
                                "loss): a tiny force drop late in the drop; none in the quasi-static test")

    def modify(self, ctx, state, params):
        # expm1: exactly 0 for b = 0, and accurate for the small b T of a drop
        return {"viscosity_scale": jnp.expm1(-self.viscosity_temperature_coefficient_per_K * state[0])}

    def __call__(self, ctx, state, params):
        c = params.constants
        m = oil_mass_kg(c.liquid_density_kg_m3, c.lower_chamber_volume_m3, c.upper_chamber_volume_m3)
        # the reduced quasi-static system has no orifice flow (its loss is below 1 Pa): no heating there
        w = ctx.get("orifice_dissipation_W", 0.0)
        return {}, temperature_rate_K_s(w, m, self.heat_capacity_J_kgK)[None]
