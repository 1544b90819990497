"""Identification of damper parameters from recordings (``python -m lsdjax.fit``)."""

from ._optimize import FitResult, adam, gauss_newton_covariance, levenberg_marquardt
from ._problems import FitError
from ._stages import StageResult, combine, drop_stage, qs_stage, validate
from ._transforms import BOUNDS, PAPER_START

__all__ = ["BOUNDS", "PAPER_START", "FitError", "FitResult", "StageResult", "adam", "combine", "drop_stage",
           "gauss_newton_covariance", "levenberg_marquardt", "qs_stage", "validate"]
