"""lsdjax: differentiable simulation and identification of liquid spring dampers.

The public API, flat (as equinox and diffrax have it):

* the three jobs: :func:`identify` (parameters from recordings, ``python -m lsdjax.fit``),
  :func:`diagnose` (the physics the model is missing, ``python -m lsdjax.diagnose``) and
  :func:`sweep` (dispersion of the landing loads, ``python -m lsdjax.sweep``), returning
  :class:`Identification`, :class:`Diagnosis` and :class:`Sweep`;
* simulation: :class:`Simulation` (model + parameters + solver), the systems
  (:class:`DamperModel`, :class:`Landing`, :class:`LocalDamper`, :class:`QuasiStatic`), the
  solver (:func:`solve`, :class:`SolverConfig`, :data:`LANDING_SOLVER`);
* parameters: :class:`ParameterSet` (``load_parameter_set`` / ``save_parameter_set``,
  ``.replace``), :class:`Parameters`, :class:`DamperParams`, ...;
* data: :func:`load_dataset`, :class:`Dataset` (the exchange format lsd-recordings/1);
* errors: :class:`LsdjaxError` and its subclasses (:mod:`lsdjax.errors`).

Global settings: importing lsdjax switches JAX to float64 (``jax_enable_x64``; pressures of
1e7 Pa next to volumes of 1e-6 m^3 need it), and nothing else.  Two settings are opt-in:
:func:`enable_compilation_cache` (JAX's persistent compilation cache, which the command lines
turn on), and ``EQX_ON_ERROR=nan`` in the environment *before* importing lsdjax, without which
JAX never stores a diffrax solve in that cache (diffrax's input checks are host callbacks; lsdjax
checks every solve's result code and outputs itself and raises :class:`SolverError`).  A
``python -m lsdjax.<command>`` process sets that variable for itself (see ``lsdjax._x64``).
"""

__version__ = "0.1.0"

from . import _x64  # noqa: E402,F401  (first: a command's EQX_ON_ERROR before equinox, then float64)
from . import catalogue, data, diagnose, errors, fit, optimize, params, physics, plots, programs, simulation, solver, sweep, synth, systems  # noqa: E402,E501
from ._cli import enable_compilation_cache  # noqa: E402
from .data import Dataset, RecordingError, load_dataset  # noqa: E402
from .diagnose import Diagnosis  # noqa: E402
from .errors import LsdjaxError, ParameterError, SolverError  # noqa: E402
from .fit import FitError, Identification, identify  # noqa: E402
from .params import (IDENTIFIED, DamperConstants, DamperParams, Parameters, ParameterSet, Smoothing,  # noqa: E402
                     VehicleParams, load_parameter_set, save_parameter_set, validate)
from .simulation import Simulation, headline_numbers  # noqa: E402
from .solver import LANDING_SOLVER, ROS34PW2, Solution, SolverConfig, check, solve  # noqa: E402
from .sweep import Sweep  # noqa: E402
from .systems import DamperModel, Landing, LocalDamper, QuasiStatic  # noqa: E402

__all__ = [
    # the three jobs (diagnose and sweep are callable packages)
    "identify", "Identification", "diagnose", "Diagnosis", "sweep", "Sweep",
    # simulation
    "Simulation", "headline_numbers", "DamperModel", "Landing", "LocalDamper", "QuasiStatic",
    "solve", "check", "Solution", "SolverConfig", "LANDING_SOLVER", "ROS34PW2",
    # parameters
    "ParameterSet", "Parameters", "DamperParams", "DamperConstants", "VehicleParams", "Smoothing", "IDENTIFIED",
    "load_parameter_set", "save_parameter_set", "validate",
    # data
    "Dataset", "load_dataset",
    # errors
    "LsdjaxError", "ParameterError", "SolverError", "RecordingError", "FitError",
    # settings
    "enable_compilation_cache",
    # subpackages and modules
    "catalogue", "data", "errors", "fit", "optimize", "params", "physics", "plots", "simulation", "solver", "synth",
    "systems",
]


def __dir__():
    return sorted(__all__ + ["__version__"])
