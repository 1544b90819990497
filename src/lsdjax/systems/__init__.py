"""Assembled vector fields: the local damper, the 3-DOF landing, the quasi-static test.

Each system composes :mod:`lsdjax.physics` effects through the one
:class:`lsdjax.physics.Effect` interface and exposes ``initial_state``,
``scale`` (characteristic state magnitudes for the solver's error norm) and
``rates(t, y, params) -> (dy/dt, outputs)``.
"""

from .. import _x64  # noqa: F401  (float64)
from .damper import DamperModel, damper_rates, max_stroke_m
from .landing import Landing
from .local_damper import LocalDamper
from .quasi_static import QuasiStatic, qs_pressure_Pa, triangle_stroke

__all__ = ["DamperModel", "damper_rates", "max_stroke_m", "Landing", "LocalDamper", "QuasiStatic", "qs_pressure_Pa", "triangle_stroke"]
