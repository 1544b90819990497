"""Identification of damper parameters from recordings: :func:`identify` (``python -m lsdjax.fit``).

The stages it chains are public too, for a notebook that wants one step at a time:
:func:`qs_stage`, :func:`drop_stage`, :func:`joint_stage`, :func:`combine`, :func:`validate`,
the model curves at given sets, :func:`qs_curves` and :func:`local_curves`, and the quasi-static
problem's parts (:func:`qs_motion`, :func:`qs_data`, :func:`qs_residual`, the bounded coordinates
:func:`pack` / :func:`unpack` of the identified parameters within :data:`BOUNDS`), and the drop
stage's calibration (:func:`local_model_bias`, :func:`simulated_drops`, :class:`LocalModelBias`,
:func:`calibrated`).
"""

from ._calibrate import LocalModelBias, calibrated, local_model_bias, simulated_drops
from ._identify import Identification, Progress, as_dataset, as_parameter_set, identify, parse_dampers
from ._problems import FitError, qs_data, qs_motion, qs_residual
from ._stages import PRIOR_WEIGHT, StageResult, combine, drop_stage, joint_stage, local_curves, qs_curves, qs_stage, validate
from ._transforms import BOUNDS, DROP_NAMES, PAPER_START, QS_NAMES, pack, to_physical, to_unconstrained, unpack

__all__ = ["BOUNDS", "DROP_NAMES", "PAPER_START", "PRIOR_WEIGHT", "QS_NAMES", "pack", "qs_data", "qs_motion", "qs_residual",
           "to_physical", "to_unconstrained", "unpack", "FitError", "LocalModelBias", "calibrated", "local_model_bias", "simulated_drops", "Identification", "Progress", "StageResult", "as_dataset", "as_parameter_set",
           "combine", "drop_stage", "identify", "joint_stage", "local_curves", "parse_dampers", "qs_curves", "qs_stage",
           "validate"]
