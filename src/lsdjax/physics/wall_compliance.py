"""Elastic expansion of the cylinder wall (a candidate missing effect).

Addition (not in the paper).  The paper's eq (10) treats the chambers as rigid; the
pressure also expands the thin cylinder wall.  Thin-wall theory for a bore of diameter
``D`` and wall thickness ``t`` (modulus ``E``, Poisson ratio ``nu``) gives the hoop strain
stresses ``sigma_theta = P D / (2 t)`` (hoop) and, with closed ends, ``sigma_z = P D / (4 t)``
(axial), hence a volumetric strain ``dV/V = 2 eps_theta + eps_z`` of::

    (D / (E t)) P                 hoop strain P D / (2 E t) only (nu = 0, no axial strain): implemented
    (5/4 - nu) (D / (E t)) P      closed ends (pressure on both end caps): 0.95 for steel (nu = 0.3)
    (1 - nu/2) (D / (E t)) P      open ends (no axial stress in the wall): 0.85 for steel

The implemented law is the first, ``dV/dP = V (D / (E t))``; the fitted parameter
``c_w = "D / (E t)"`` therefore absorbs the end condition's factor (and any other
compliance proportional to the wetted bore length, e.g. seals).  It is the same bore
wall for both chambers, so the expansion of a chamber is that of its *wetted bore
length* ``L_i = V_i / A_i``: ``dV_i/dP = c_w A_P1 L_i``, i.e.::

    C_w,1 = c_w V1                  (chamber 1 fills the bore, A = A_P1)
    C_w,2 = c_w V2 A_P1 / A_P2      (annulus around the rod: A_P1 / A_P2 = 1.10 for Table 1)

added to the ``chamber_compliance{1,2}_m3_Pa`` input ports of the damper, where they add to
the fluid's ``(V_i - V_v,i) / B_i`` in eq (10).  ``c_w = 0`` gives zero exactly (the
paper's rigid chambers).  The wall's extra volume is not added to ``V_i`` elsewhere
(force areas, the ``mass{1,2}_kg`` outputs): the volume is a fraction ``c_w P`` of
``V_i``, below 1e-3 for steel at 10 MPa.

Size: steel (``E = 200 GPa``), ``D = 40 mm``, ``t = 3 mm``: ``D/(E t) = 6.7e-11`` 1/Pa; the
Table 1 bore ``D = 50 mm`` with ``t = 3 mm``: ``8.3e-11`` 1/Pa.  The liquid's compressibility
is ``1 / B_liq = 1.0e-9`` 1/Pa at Patm (``0.75e-9`` at 30 MPa), so a steel wall softens the
liquid spring by 6-10 % (factor ``1 / (1 + B c_w)``); the upper bound 2e-9 1/Pa (a thin
aluminium or composite wall, trapped compliant parts) cuts it to a third or less.

Signature: both test kinds, wherever the pressure is high: the liquid-spring stiffness
(force per stroke, above the few-mm air-collapse knee of the quasi-static test) falls by
the factor ``1 / (1 + B c_w)``, the drops' peak force and pressures are lower and the
stroke larger.  Nearly degenerate with a lower liquid bulk modulus: only the pressure
dependence differs (``B_liq`` rises with ``P`` through ``C_B``, the wall's compliance does
not), so ``c_w`` trades off against ``liquid_bulk_modulus_Pa`` and ``bulk_modulus_slope``.
Mean damper, 0.04 m drop, ``c_w = 1e-9 1/Pa``: peak force -23 %, maximum stroke 25.9 mm
instead of 16.8 mm, rebound -2.7 mm.

The reduced quasi-static system (:mod:`lsdjax.systems.quasi_static`) adds the wall's volume
``(C_w,1 + C_w,2) (P - Patm)`` to its algebraic mass balance: exact at its one common
pressure, since the total ``c_w A_P1 (V1/A_P1 + V2/A_P2)`` does not change with the stroke.
Against the full model (which leaves that volume out of its fluid volume, above) it differs
by a fraction below ``c_w P`` (``tests/test_quasi_static.py``: peak pressure 0.15 % at
8.3e-11 1/Pa, where the wall lowers the quasi-static peak force by 11 %).
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from . import chambers
from ._effect import Effect, parameter

__all__ = ["WallCompliance", "wall_compliance_m3_Pa"]


def wall_compliance_m3_Pa(volume_m3, wall_compliance_per_Pa, bore_area_m2, chamber_area_m2):
    """Chamber compliance of the elastic bore, ``dV/dP = c_w V A_bore / A_chamber`` (m^3/Pa).

    Addition (not in the paper).  Physics: thin-wall hoop strain, ``dV/V = (D / (E t)) dP`` per
    unit wetted bore length ``V / A_chamber`` (module docstring).  Units: ``V`` m^3,
    ``c_w = D / (E t)`` 1/Pa, areas m^2.  Signature: lower pressure stiffness of the liquid
    spring at high pressure, in both test kinds (quasi-static slope above the air knee, drop
    peak force), degenerate with a lower liquid bulk modulus.
    """
    return wall_compliance_per_Pa * volume_m3 * (bore_area_m2 / chamber_area_m2)


class WallCompliance(Effect):
    """Elastic cylinder wall, ``dV_i/dP = (D / (E t)) V_i A_P1 / A_i`` (hoop strain, thin wall)."""

    wall_compliance_per_Pa: jnp.ndarray = parameter(0.0)

    name: ClassVar[str] = "wall_compliance"
    equations: ClassVar[str] = "addition (modifies eq 10)"
    ports: ClassVar[tuple[str, ...]] = ("chamber_compliance1_m3_Pa", "chamber_compliance2_m3_Pa")
    parameters: ClassVar[dict] = {"wall_compliance_per_Pa": (0.0, 2.0e-9, 0.0, "1/Pa")}
    signature: ClassVar[str] = ("both test kinds: lower liquid-spring stiffness at high pressure (quasi-static slope above "
                                "the air knee, drop peak force and pressures lower, stroke larger); trades off against the "
                                "liquid bulk modulus")

    def modify(self, ctx, state, params):
        c = params.constants
        a1, a2 = chambers.piston_areas(c.cylinder_diameter_m, c.rod_diameter_m)
        cw = self.wall_compliance_per_Pa
        return {
            "chamber_compliance1_m3_Pa": wall_compliance_m3_Pa(ctx["v1_m3"], cw, a1, a1),
            "chamber_compliance2_m3_Pa": wall_compliance_m3_Pa(ctx["v2_m3"], cw, a1, a2),
        }
