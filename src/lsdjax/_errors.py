"""Exception types of lsdjax (the data layer has its own, RecordingError)."""


class LsdjaxError(Exception):
    """Base class of the errors lsdjax raises on purpose."""


class ParameterError(LsdjaxError, ValueError):
    """A parameter or configuration value is missing, malformed or outside its physical range."""


class SolverError(LsdjaxError, RuntimeError):
    """The ODE solver failed (step limit, non-finite state); the message names the run."""
