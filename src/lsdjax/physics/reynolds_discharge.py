"""Reynolds-number dependent orifice discharge coefficient (a candidate missing effect).

Addition (not in the paper).  Eq (11) uses one constant ``C_d`` at every flow rate; a
real short orifice loses discharge coefficient as the flow slows and turns laminar.
A common one-parameter law for the transition is::

    C_d(Re) = C_d,inf / sqrt(1 + Re_t / Re)

with ``C_d,inf`` the identified ``damper.discharge_coefficient`` (times the
``discharge_coefficient_scale`` input port) and ``Re`` the Reynolds number of one of the
``n = orifice_count`` identical holes that share the total area ``A_o``::

    a = A_o / n,  q = Q / n,  d_h = sqrt(4 a / pi),  Re = rho |q| d_h / (mu a)

Derivation of the extra loss.  One hole's turbulent loss with this ``C_d`` is::

    dP = rho q |q| / (2 C_d^2 a^2)
       = rho q |q| / (2 C_d,inf^2 a^2) * (1 + Re_t / Re)
       = [eq (11) turbulent term] + rho q |q| Re_t mu a / (rho |q| d_h 2 C_d,inf^2 a^2)
       = [eq (11) turbulent term] + Re_t mu q / (2 C_d,inf^2 a d_h)

The first term is eq (11)'s (the turbulent loss of ``n`` equal holes is that of one hole
of area ``A_o``); with ``q = Q / n`` and ``a = A_o / n`` the second is ``R Q`` with::

    R = Re_t mu / (2 C_d,inf^2 A_o d_h)     [Pa s / m^3],   d_h = sqrt(4 A_o / (n pi))

The density cancels (``|q|`` and ``rho`` leave with ``Re``), so the extra loss is exactly
linear in ``Q``: it is added to the damper's ``orifice_linear_resistance_Pa_s_m3`` input
port, and the smooth ``|Q|`` of eq (11) is untouched.  ``Re_t = 0`` gives ``R = 0``
exactly (the paper's orifice).

``mu`` is the liquid viscosity ``constants.liquid_viscosity_Pa_s`` times the
``viscosity_scale`` input port as seen by this effect (so a viscosity effect placed
*before* it in ``DamperModel.effects`` also changes ``R``); the air correction of eq (25),
0.16 % here, is left out because the mixture viscosity is not known before the stage
that computes it.  Only the product ``Re_t mu`` is identifiable: if the oil's true
viscosity is 10x the printed 9.6 mPa s (see ``configs/paper.toml``), a fitted ``Re_t`` is
10x the physical one.

Size: ``R = 1.80e5 Re_t`` Pa s/m^3 for Table 1 (``d_h = 3.39 mm``), against the laminar
term of eq (11), ``8 pi mu l_h n / A_o^2 = 8.9e6`` Pa s/m^3: ``Re_t = 50`` doubles the
linear loss, ``Re_t = 1000`` multiplies it by 21.  At the drops' 1e-3 m^3/s the hole
Reynolds number is about 1.9e4 (with the printed viscosity).

Signature: drops only (in the 0.2 mm/s quasi-static test the orifice loss is negligible
either way): a force (and ``P1 - P2``) excess proportional to the flow rate, largest
*relative* to the turbulent loss at low flow (touchdown onset, near maximum stroke, slow
rebound); more energy dissipated early, so a smaller maximum stroke, a lower
(spring-dominated) peak force and a smaller rebound.  Mean damper, 0.04 m drop,
``Re_t = 1000``: 150 N more compression force at touchdown, peak force -3.1 %, maximum
stroke -0.45 mm, rebound -1.0 mm.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from ._effect import Effect, parameter

__all__ = [
    "ReynoldsDischarge", "hydraulic_diameter_m", "reynolds_number", "discharge_coefficient", "linear_resistance_Pa_s_m3",
]


def hydraulic_diameter_m(orifice_area_m2, orifice_count):
    """Diameter of one of ``n`` round holes sharing the total area ``A_o``: ``sqrt(4 A_o / (n pi))`` (m).

    Addition (not in the paper).  Physics: round holes assumed.  Signature: none by itself;
    it sets the Reynolds number of :func:`reynolds_number`.
    """
    return jnp.sqrt(4.0 * orifice_area_m2 / (orifice_count * jnp.pi))


def reynolds_number(flow_m3_s, density_kg_m3, viscosity_Pa_s, orifice_area_m2, orifice_count):
    """Reynolds number of one hole, ``rho |Q/n| d_h / (mu A_o/n)`` (dimensionless).

    Addition (not in the paper).  Physics: mean velocity ``Q / A_o`` in each of the ``n``
    holes, length scale the hole diameter.  Units: ``Q`` m^3/s, ``rho`` kg/m^3, ``mu`` Pa s,
    ``A_o`` m^2.  Signature: none by itself (used to check :func:`linear_resistance_Pa_s_m3`).
    Sharp ``|Q|``: for checks, not for the vector field.
    """
    a = orifice_area_m2 / orifice_count
    q = flow_m3_s / orifice_count
    return density_kg_m3 * jnp.abs(q) * hydraulic_diameter_m(orifice_area_m2, orifice_count) / (viscosity_Pa_s * a)


def discharge_coefficient(reynolds, discharge_coefficient_inf, transition_reynolds):
    """``C_d(Re) = C_d,inf / sqrt(1 + Re_t / Re)`` (dimensionless).

    Addition (not in the paper).  Physics: laminar-turbulent transition of a short orifice:
    ``C_d -> C_d,inf`` for ``Re >> Re_t``, ``C_d ~ C_d,inf sqrt(Re / Re_t)`` (laminar) for
    ``Re << Re_t``.  Signature: as :class:`ReynoldsDischarge`.  For checks; the vector field
    uses the exact equivalent linear resistance :func:`linear_resistance_Pa_s_m3`.
    """
    return discharge_coefficient_inf / jnp.sqrt(1.0 + transition_reynolds / reynolds)


def linear_resistance_Pa_s_m3(transition_reynolds, viscosity_Pa_s, orifice_area_m2, orifice_count, discharge_coefficient_inf):
    """Extra linear orifice resistance ``R = Re_t mu / (2 C_d,inf^2 A_o d_h)`` (Pa s/m^3).

    Addition (not in the paper).  Physics: the turbulent loss of eq (11) with ``C_d(Re)`` of
    :func:`discharge_coefficient` is eq (11)'s turbulent term plus ``R Q`` (derivation in the
    module docstring; ``d_h`` from :func:`hydraulic_diameter_m`).  Units: ``mu`` Pa s,
    ``A_o`` m^2, result Pa s/m^3 (loss in Pa per m^3/s of flow).  Signature: a pressure
    difference ``R Q`` across the orifice, in phase with the flow, so a damper-force excess
    proportional to stroke velocity in drops; negligible in the quasi-static test.
    """
    d_h = hydraulic_diameter_m(orifice_area_m2, orifice_count)
    return transition_reynolds * viscosity_Pa_s / (2.0 * discharge_coefficient_inf**2 * orifice_area_m2 * d_h)


class ReynoldsDischarge(Effect):
    """Discharge coefficient falling at low Reynolds number, as an extra linear orifice resistance."""

    transition_reynolds: jnp.ndarray = parameter(0.0)

    name: ClassVar[str] = "reynolds_discharge"
    equations: ClassVar[str] = "addition (modifies eq 11)"
    ports: ClassVar[tuple[str, ...]] = ("orifice_linear_resistance_Pa_s_m3",)
    parameters: ClassVar[dict] = {"transition_reynolds": (0.0, 5000.0, 0.0, "1")}
    signature: ClassVar[str] = ("drops: damper force and P1 - P2 raised in proportion to the flow rate, most visible relative "
                                "to the turbulent loss at low flow (touchdown onset, near maximum stroke, rebound); "
                                "quasi-static test unaffected")

    def modify(self, ctx, state, params):
        c, d = params.constants, params.damper
        mu = c.liquid_viscosity_Pa_s * ctx.get("viscosity_scale", 1.0)
        cd = d.discharge_coefficient * ctx.get("discharge_coefficient_scale", 1.0)
        r = linear_resistance_Pa_s_m3(self.transition_reynolds, mu, c.orifice_area_m2, c.orifice_count, cd)
        return {"orifice_linear_resistance_Pa_s_m3": r}
