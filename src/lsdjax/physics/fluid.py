"""Liquid / entrapped-air mixture: density, effective bulk modulus, viscosity.

Paper section 3.2.4, eqs (16)-(25) (case 1, air only) and eq (30) (with vapour).
Everything is written per *unit volume of liquid at atmospheric pressure*, as the
paper does: ``V_liq(P_atm) = 1`` and ``V_air(P_atm) = x_a / (1 - x_a)``.

Reconstructions (the PDF lost these equations; rebuilt from the surrounding
text and checked in ``tests/test_physics_fluid.py``):

* eq (19)+(22): ``V_liq(P) = rho_liq(Patm)/rho_liq(P) = (B_liq(Patm)/B_liq(P))**(1/C_B)``,
  obtained by integrating the tangent bulk modulus ``d rho / rho = dP / B_liq(P)``
  with the linear law of eq (21).
* eq (23): ``rho_fluid(P) = m_fluid / (V_liq(P) + V_air(P))`` with eqs (17), (19), (20).
* eq (24): ``B_fluid = rho dP/d rho = (V_liq + V_air) / (V_liq/B_liq + V_air/(n P))``,
  the exact tangent modulus of eq (23) (checked against ``jax.grad``).
* eq (25): ``mu = mu_l (1 + K V_air / (V_air + V_liq))``; the coefficient ``K`` is
  not given in the paper (it cites Hayward's experiments); Hayward's rule of
  thumb of +1.5 % viscosity per 1 % air by volume gives ``K = 1.5``.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp


class FluidState(eqx.Module):
    """Properties of the fluid (liquid + entrapped air) at one chamber pressure."""

    density_kg_m3: jnp.ndarray
    bulk_modulus_Pa: jnp.ndarray
    viscosity_Pa_s: jnp.ndarray
    liquid_volume: jnp.ndarray  # per unit liquid volume at Patm (dimensionless)
    air_volume: jnp.ndarray  # per unit liquid volume at Patm (dimensionless)


def liquid_bulk_modulus(pressure_Pa, liquid_bulk_modulus_Pa, bulk_modulus_slope, atmospheric_pressure_Pa):
    """Eq (21): ``B_liq(P) = C_B (P - Patm) + B_liq(Patm)``."""
    return bulk_modulus_slope * (pressure_Pa - atmospheric_pressure_Pa) + liquid_bulk_modulus_Pa


def liquid_volume(pressure_Pa, liquid_bulk_modulus_Pa, bulk_modulus_slope, atmospheric_pressure_Pa):
    """Eqs (19), (22) (reconstructed): liquid volume per unit liquid volume at Patm."""
    b = liquid_bulk_modulus(pressure_Pa, liquid_bulk_modulus_Pa, bulk_modulus_slope, atmospheric_pressure_Pa)
    return (liquid_bulk_modulus_Pa / b) ** (1.0 / bulk_modulus_slope)


def air_volume(pressure_Pa, air_content, polytropic_exponent, atmospheric_pressure_Pa):
    """Eq (20): polytropic air, ``V_air(P) = x_a/(1-x_a) (Patm/P)**(1/n)``."""
    return air_content / (1.0 - air_content) * (atmospheric_pressure_Pa / pressure_Pa) ** (1.0 / polytropic_exponent)


def fluid_mass(air_content, liquid_density_kg_m3, air_density_kg_m3):
    """Eq (17): fluid mass per unit liquid volume at Patm (kg per m^3 of liquid)."""
    return liquid_density_kg_m3 + air_density_kg_m3 * air_content / (1.0 - air_content)


def fluid_state(
    pressure_Pa,
    *,
    air_content,
    liquid_bulk_modulus_Pa,
    bulk_modulus_slope,
    polytropic_exponent,
    liquid_density_kg_m3,
    air_density_kg_m3,
    liquid_viscosity_Pa_s,
    viscosity_air_coefficient,
    atmospheric_pressure_Pa,
    vapor_volume_per_liquid=0.0,
):
    """Density (eq 23), effective bulk modulus (eq 24) and viscosity (eq 25 / 30).

    ``vapor_volume_per_liquid`` is the vapour volume per unit liquid volume at
    Patm; it only enters the viscosity (eq 30: the vapour counts as entrained
    gas). Its compliance is handled by :mod:`lsdjax.physics.cavitation`.
    """
    b_liq = liquid_bulk_modulus(pressure_Pa, liquid_bulk_modulus_Pa, bulk_modulus_slope, atmospheric_pressure_Pa)
    v_liq = (liquid_bulk_modulus_Pa / b_liq) ** (1.0 / bulk_modulus_slope)
    v_air = air_volume(pressure_Pa, air_content, polytropic_exponent, atmospheric_pressure_Pa)
    v_tot = v_liq + v_air
    rho = fluid_mass(air_content, liquid_density_kg_m3, air_density_kg_m3) / v_tot
    bulk = v_tot / (v_liq / b_liq + v_air / (polytropic_exponent * pressure_Pa))
    mu = viscosity(v_liq, v_air, vapor_volume_per_liquid, liquid_viscosity_Pa_s, viscosity_air_coefficient)
    return FluidState(rho, bulk, mu, v_liq, v_air)


def viscosity(liquid_volume_, air_volume_, vapor_volume_per_liquid, liquid_viscosity_Pa_s, viscosity_air_coefficient):
    """Eq (25), and eq (30) with vapour counted as entrained gas: ``mu_l (1 + K gas / (gas + V_liq))``."""
    gas = air_volume_ + vapor_volume_per_liquid
    return liquid_viscosity_Pa_s * (1.0 + viscosity_air_coefficient * gas / (gas + liquid_volume_))
