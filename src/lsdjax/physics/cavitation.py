"""Cavitation: vapour volume that holds a chamber at the vapour pressure.

Paper section 3.2.3, eqs (14), (15), (26)-(30); assumption 3: the vapour forms
and collapses instantaneously at the vapour pressure ``P_v`` (0.05 bar).

Sharp model (the paper, solved with event restarts): when ``P_j`` reaches
``P_v`` while still falling, ``P_j`` is held at ``P_v`` and the vapour volume
takes up the whole volume mismatch, ``dV_v/dt = -r_j`` (eq 15, with
``d rho_m(P_v)/dt = 0`` as the paper derives below eq 29); when ``V_v`` has
collapsed back to zero the pressure equation (10) takes over again.

Smooth model (an addition; the sharp model is its limit): instantaneous phase
equilibrium is written as an equilibrium vapour volume that grows steeply as
the pressure falls through ``P_v``::

    V_v,eq(P) = eps_V exp((P_v - P) / w_P),    C_v(P) = -dV_v,eq/dP = V_v,eq / w_P

``C_v`` is a compliance in parallel with the fluid's (see
:mod:`lsdjax.physics.chambers`).  Above ``P_v + 10 w_P`` it vanishes and eq
(10) is recovered; below ``P_v`` it dominates, so the pressure stays within a
few ``w_P`` of ``P_v`` (``P = P_v - w_P ln(V_v/eps_V)``) while ``V_v`` absorbs
the volume rate, which is eq (15) as ``w_P -> 0``.  Defaults ``w_P = 100 Pa``,
``eps_V = 1e-12 m^3``: a vapour volume of 1 cm^3 sits 1.4 kPa below ``P_v``.
"""

from __future__ import annotations

import jax.numpy as jnp


def vapor_compliance_m3_Pa(pressure_Pa, vapor_pressure_Pa, pressure_width_Pa, volume_scale_m3):
    """Smooth-model vapour compliance ``C_v(P)`` (addition; eq 15 in the limit)."""
    x = jnp.minimum((vapor_pressure_Pa - pressure_Pa) / pressure_width_Pa, 60.0)
    return volume_scale_m3 * jnp.exp(x) / pressure_width_Pa


def mixture_density_at_vapor_pressure(fluid_mass_per_liquid, liquid_volume_at_pv, air_volume_at_pv):
    """Eq (29) (reconstructed): density ``rho_m(P_v)`` of the air-liquid mixture, vapour excluded."""
    return fluid_mass_per_liquid / (liquid_volume_at_pv + air_volume_at_pv)


def vapor_volume_from_mass_m3(fluid_mass_kg, chamber_volume_m3, mixture_density_kg_m3, vapor_pressure_Pa, vapor_molar_mass_kg_mol, gas_constant, temperature_K):
    """Eq (14): vapour volume of a chamber at ``P_v`` from its mass balance.

    ``V_v = (m_f - rho_m V) / (M_v P_v / (R T) - rho_m)``; used by the sharp
    reference model and to check the smooth one.
    """
    rho_vapor = vapor_molar_mass_kg_mol * vapor_pressure_Pa / (gas_constant * temperature_K)
    return (fluid_mass_kg - mixture_density_kg_m3 * chamber_volume_m3) / (rho_vapor - mixture_density_kg_m3)


def vapor_per_liquid(vapor_volume_m3, chamber_volume_m3, liquid_volume, air_volume):
    """Vapour volume per unit liquid volume at Patm, for the viscosity of eq (30)."""
    mixture_volume = jnp.maximum(chamber_volume_m3 - vapor_volume_m3, 1e-12)
    return vapor_volume_m3 / mixture_volume * (liquid_volume + air_volume)


import equinox as _eqx  # noqa: E402


class EquilibriumVapor(_eqx.Module):
    """Cavitation slot: smooth instantaneous-equilibrium vapour (eqs 14-15, 26-30)."""

    name = "cavitation"
    equations = "14-15, 26-30"

    def compliance(self, pressure_Pa, params):
        c, w = params.constants, params.smoothing
        return vapor_compliance_m3_Pa(pressure_Pa, c.vapor_pressure_Pa, w.cavitation_pressure_width_Pa, w.cavitation_volume_scale_m3)


class NoCavitation(_eqx.Module):
    """Cavitation slot switched off: pressures may fall below the vapour pressure."""

    name = "no_cavitation"
    equations = "-"

    def compliance(self, pressure_Pa, params):
        return jnp.zeros_like(pressure_Pa)
