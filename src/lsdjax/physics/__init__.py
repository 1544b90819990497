"""Physical effects, one module each, pure JAX (no I/O, no solver).

==================  ==========================  =======================================
module              paper equations             what
==================  ==========================  =======================================
geometry            2, 4-6                      strut angles, strokes, stroke rates
chambers            7-10                        chamber volumes, pressure rates, force
fluid               16-25, 30                   density, bulk modulus, viscosity
orifice             11-13                       laminar/turbulent loss, inertance
cavitation          14-15, 26-30                vapour volume at the vapour pressure
seal_friction       31-34                       reset-integral seal friction
aux_strut           35                          auxiliary strut spring-damper
ground              33, 36-37                   footpad contact and friction
end_stops           addition                    top-out / bottom-out stops
smooth              addition                    smooth switches and their widths
==================  ==========================  =======================================

Candidate missing effects (additions; the catalogue is :mod:`lsdjax.catalogue`):
body_flexibility, strut_compliance, joint_freeplay, ground_compliance,
reynolds_discharge, air_release, wall_compliance, oil_heating,
viscous_seal_friction, transducer (observation models: first-order lag and delay,
second-order transducers), asymmetric_landing
(initial condition); discovered_term (a sparse sum of library terms at one place of the
model, found beyond the catalogue).
"""

from .. import _x64  # noqa: F401  (float64)
from . import aux_strut, cavitation, chambers, end_stops, fluid, geometry, ground, orifice, seal_friction, smooth
from ._effect import Effect, apply_effects, apply_modifiers, describe
from .aux_strut import AuxStrut
from .cavitation import EquilibriumVapor, NoCavitation
from .end_stops import EndStops
from .ground import GroundContact, GroundFriction
from .seal_friction import ResetIntegralSealFriction

__all__ = [
    "Effect", "apply_effects", "apply_modifiers", "describe", "AuxStrut", "EquilibriumVapor", "NoCavitation", "EndStops", "GroundContact",
    "GroundFriction", "ResetIntegralSealFriction", "aux_strut", "cavitation", "chambers", "end_stops",
    "fluid", "geometry", "ground", "orifice", "seal_friction", "smooth",
]
