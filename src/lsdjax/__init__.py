"""lsdjax: differentiable simulation and identification of liquid spring dampers.

The JAX-based parts are imported lazily, so ``lsdjax.data`` (the exchange
format, numpy only) can be used without loading JAX.  Any JAX-based module
enables float64 on import (``lsdjax._x64``).  Importing lsdjax sets ``EQX_ON_ERROR=nan``
unless it is already set, so that compiled solves can be stored in JAX's persistent
compilation cache (see ``lsdjax._x64``).
"""

import os
from importlib import import_module

# Before equinox is imported anywhere: see lsdjax/_x64.py (persistent compilation cache).
os.environ.setdefault("EQX_ON_ERROR", "nan")

from .errors import LsdjaxError, ParameterError, SolverError

__version__ = "0.1.0"

_LAZY = {
    "IDENTIFIED": "params", "DamperConstants": "params", "DamperParams": "params", "ParameterSet": "params",
    "Parameters": "params", "Smoothing": "params", "VehicleParams": "params", "load_parameter_set": "params",
    "save_parameter_set": "params", "validate": "params",
    "LANDING_SOLVER": "solver", "ROS34PW2": "solver", "Solution": "solver", "SolverConfig": "solver", "check": "solver",
    "solve": "solver",
    "DamperModel": "systems", "Landing": "systems", "LocalDamper": "systems", "QuasiStatic": "systems",
    "Simulation": "simulation", "headline_numbers": "simulation",
}
_SUBMODULES = {"physics", "systems", "params", "solver", "simulation", "data", "plots", "fit", "synth", "catalogue"}

__all__ = ["LsdjaxError", "ParameterError", "SolverError", *_LAZY, *sorted(_SUBMODULES)]


def __getattr__(name):
    if name in _LAZY:
        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    if name in _SUBMODULES:
        return import_module(f".{name}", __name__)
    raise AttributeError(f"module 'lsdjax' has no attribute {name!r}")
