"""Orifice flow between the chambers: laminar + turbulent loss and inertance.

Paper section 3.2.2, eqs (11)-(13).  ``Q`` (m^3/s) is a state; it runs from
chamber 1 to chamber 2 (positive in compression).  The real damper has two
identical orifices of total area ``A_o``.  Lumping ``n`` parallel orifices into
one of the total area is exact for the turbulent loss and the inertance, but
not for the laminar loss: ``n`` holes of area ``A_o/n`` each carrying ``Q/n``
lose ``8 pi mu l_h Q n / A_o^2``.  The ``orifice_count`` factor (default 2, an
addition; ``1`` is eq (11) as printed) keeps it right.  It is below 1 % of the
loss in the drops.

* eq (11): ``dP_f = 8 pi mu l_h Q / A_o^2 + rho Q |Q| / (2 (C_d A_o)^2)``
  (Hagen-Poiseuille for the laminar part, written with the area).
* eq (12): ``I_h = rho l_h / (C_c A_o)``.
* eq (13): ``dQ/dt = (P1 - P2 - dP_f) / I_h``.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import smooth


def pressure_loss_Pa(flow_m3_s, density_kg_m3, viscosity_Pa_s, orifice_length_m, orifice_area_m2, discharge_coefficient, flow_width_m3_s, orifice_count=1.0):
    """Eq (11): laminar + turbulent pressure loss; ``|Q|`` smoothed with ``flow_width_m3_s``.

    ``orifice_count`` parallel holes sharing the total area (laminar term x n).
    """
    laminar = 8.0 * jnp.pi * viscosity_Pa_s * orifice_length_m * orifice_count / orifice_area_m2**2 * flow_m3_s
    turbulent = density_kg_m3 * smooth.signed_square(flow_m3_s, flow_width_m3_s) / (
        2.0 * (discharge_coefficient * orifice_area_m2) ** 2
    )
    return laminar + turbulent


def inertance_kg_m4(density_kg_m3, orifice_length_m, orifice_area_m2, contraction_coefficient):
    """Eq (12): fluid inertance of the orifice column."""
    return density_kg_m3 * orifice_length_m / (contraction_coefficient * orifice_area_m2)


def flow_rate_derivative(pressure_difference_Pa, pressure_loss_Pa_, inertance):
    """Eq (13): ``dQ/dt``."""
    return (pressure_difference_Pa - pressure_loss_Pa_) / inertance
