"""lsdjax: differentiable simulation and identification of liquid spring dampers.

Importing lsdjax enables float64 in JAX (pressures ~1e7 Pa next to volumes ~1e-6 m^3
need it).
"""

import jax

jax.config.update("jax_enable_x64", True)

from . import physics, systems  # noqa: E402
from ._errors import LsdjaxError, ParameterError, SolverError  # noqa: E402
from .params import (  # noqa: E402
    IDENTIFIED, DamperConstants, DamperParams, ParameterSet, Parameters, Smoothing, VehicleParams,
    load_parameter_set, save_parameter_set, validate,
)
from .solve import Solution, SolverConfig, check, solve  # noqa: E402
from .systems import DamperModel, Landing, LocalDamper, QuasiStatic  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "IDENTIFIED", "DamperConstants", "DamperModel", "DamperParams", "Landing", "LocalDamper", "LsdjaxError",
    "ParameterError", "ParameterSet", "Parameters", "QuasiStatic", "Smoothing", "Solution", "SolverConfig",
    "SolverError", "VehicleParams", "check", "load_parameter_set", "save_parameter_set", "solve", "validate",
    "physics", "systems",
]
