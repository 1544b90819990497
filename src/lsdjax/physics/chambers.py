"""The two damper chambers: volumes and pressure rates.

Paper section 3.2.1, eqs (7)-(10).  Chamber 1 is the full-bore chamber ahead of
the piston (volume falls in compression), chamber 2 the annular rod-side chamber
(volume grows in compression); the orifice flow ``Q`` runs from 1 to 2.

Reconstructed eq (9): ``V1 = V01 - A_P1 s_p``, ``V2 = V02 + A_P2 s_p`` with
``A_P1 = pi D^2/4`` (cylinder bore) and ``A_P2 = pi (D^2 - d^2)/4`` (annulus).
Table 1 supports it: ``V01 / A_P1 = 90.1 mm`` (the travel) and ``V02 / A_P2 = 1.0 mm``.

Reconstructed eq (10), written with the vapour compliance of
:mod:`lsdjax.physics.cavitation` (``C_v = 0`` gives the paper's eq (10) exactly)::

    r_i   = (mass inflow_i) / rho_i - dV_i/dt          [m^3/s]
    dP_i  = r_i / ((V_i - V_v,i) / B_i + C_v,i)
    dV_v,i = -C_v,i dP_i                                (eq 15 in the sharp limit)

which is exactly ``d/dt [rho_i(P_i) (V_i - V_v,i)] = mass inflow_i``: chamber
fluid mass changes only through the orifice.
"""

from __future__ import annotations

import jax.numpy as jnp


def piston_areas(cylinder_diameter_m, rod_diameter_m):
    """Wetted piston areas ``(A_P1, A_P2)`` in m^2 (eq 9 reconstruction)."""
    a1 = jnp.pi * cylinder_diameter_m**2 / 4.0
    a2 = jnp.pi * (cylinder_diameter_m**2 - rod_diameter_m**2) / 4.0
    return a1, a2


def chamber_volumes(stroke_m, velocity_m_s, v01_m3, v02_m3, area1_m2, area2_m2):
    """Eq (9): ``(V1, V2, dV1/dt, dV2/dt)`` for stroke ``s_p`` (compression positive)."""
    v1 = v01_m3 - area1_m2 * stroke_m
    v2 = v02_m3 + area2_m2 * stroke_m
    return v1, v2, -area1_m2 * velocity_m_s, area2_m2 * velocity_m_s


def pressure_rate(volume_m3, volume_rate_m3_s, vapor_volume_m3, mass_inflow_kg_s, density_kg_m3, bulk_modulus_Pa, vapor_compliance_m3_Pa,
                  extra_compliance_m3_Pa=0.0):
    """Eq (10) with eq (15): returns ``(dP/dt, dV_v/dt)`` of one chamber.

    ``extra_compliance_m3_Pa`` (addition, 0 in the paper): a further volume that grows with
    pressure, ``dV/dP``, such as the cylinder wall's elastic expansion.
    """
    r = mass_inflow_kg_s / density_kg_m3 - volume_rate_m3_s
    compliance = (volume_m3 - vapor_volume_m3) / bulk_modulus_Pa + vapor_compliance_m3_Pa + extra_compliance_m3_Pa
    dp = r / compliance
    return dp, -vapor_compliance_m3_Pa * dp


def pressure_force_N(p1_Pa, p2_Pa, area1_m2, area2_m2, atmospheric_pressure_Pa):
    """Hydraulic part of the damper force, compression positive (section 3.5).

    ``F = A_P1 (P1 - Patm) - A_P2 (P2 - Patm)``. The paper writes
    ``A_P1 P1 - A_P2 P2``; gauge pressures are used because the atmosphere acts
    on the exposed rod end, so the fully extended damper at Patm carries no force.
    """
    return area1_m2 * (p1_Pa - atmospheric_pressure_Pa) - area2_m2 * (p2_Pa - atmospheric_pressure_Pa)
