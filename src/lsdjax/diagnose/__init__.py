"""Find the missing physics: locate a mismatch, name the effect, model it, show the fit improve.

``lsdjax.diagnose(dataset, ...)`` (this package is callable: it is :func:`diagnose`) returns a
:class:`Diagnosis`; ``python -m lsdjax.diagnose`` is its command line.  Modules, in the order
the data flows: ``_problem`` (records -> batched residuals), ``_locate`` (where the residual
lives: phases, spectra, states, channels), ``_select`` (batched fits, information criterion,
held-out prediction), ``_run`` (the loop), ``_beyond`` (beyond the catalogue: where physics is
missing, its few-term form and reading, the model with it), ``_report`` (report.md, diagnosis.toml, figures), ``_api`` (:func:`diagnose`).
The candidate effects are in :mod:`lsdjax.catalogue`, one physics module each.
"""

import sys as _sys
import types as _types

from ..catalogue import CATALOGUE, Candidate
from ._api import Progress, diagnose
from ._run import Diagnosis

__all__ = ["CATALOGUE", "Candidate", "Diagnosis", "Progress", "diagnose"]


class _CallableModule(_types.ModuleType):
    """The package :mod:`lsdjax.diagnose`, callable as its function :func:`diagnose`."""

    def __call__(self, *args, **kwargs):
        return diagnose(*args, **kwargs)

    __call__.__doc__ = diagnose.__doc__


_sys.modules[__name__].__class__ = _CallableModule
