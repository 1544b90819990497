"""The errors lsdjax raises on purpose: one hierarchy, no JAX.

Every error a user can cause (bad data, a bad configuration, a solver that fails) is an
:class:`LsdjaxError`, so ``except lsdjax.LsdjaxError`` catches them all and anything else is
a bug.  The data layer's :class:`lsdjax.data.RecordingError` (a dataset that breaks the
exchange format) and :class:`lsdjax.data.PrepError` are subclasses too.
"""


class LsdjaxError(Exception):
    """Base class of the errors lsdjax raises on purpose."""


class ParameterError(LsdjaxError, ValueError):
    """A parameter or configuration value is missing, malformed or outside its physical range."""


class SolverError(LsdjaxError, RuntimeError):
    """The ODE solver failed (step limit, non-finite state); the message names the run."""
