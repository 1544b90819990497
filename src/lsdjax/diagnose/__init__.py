"""Find the missing physics: locate a mismatch, name the effect, model it, show the fit improve.

``python -m lsdjax.diagnose`` (see :mod:`lsdjax.diagnose.__main__`).  Modules, in the order
the data flows: ``_problem`` (records -> batched residuals), ``_locate`` (where the residual
lives: phases, spectra, states, channels), ``_select`` (batched fits, information criterion,
held-out prediction), ``_run`` (the loop), ``_discover`` (learned residual and sparse
regression), ``_report`` (report.md, diagnosis.toml, figures).  The candidate effects are
in :mod:`lsdjax.catalogue`, one physics module each.
"""

from ..catalogue import CATALOGUE, Candidate

__all__ = ["CATALOGUE", "Candidate", "diagnose"]


def diagnose(*args, **kwargs):
    """:func:`lsdjax.diagnose._run.diagnose` (imported on first use)."""
    from ._run import diagnose as run

    return run(*args, **kwargs)
