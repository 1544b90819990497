"""The errors lsdjax raises on purpose: one hierarchy, no JAX.

Every error a user can cause (bad data, a bad configuration, a solver that fails) is an
:class:`LsdjaxError`, so ``except lsdjax.LsdjaxError`` catches them all and anything else is
a bug.  The data layer's :class:`lsdjax.data.RecordingError` (a dataset that breaks the
exchange format) and :class:`lsdjax.data.PrepError` are subclasses too.

:func:`check_folder` checks an output folder before any work (the command lines' ``--out``, the
API's ``checkpoint_dir``), so a folder that cannot be written is an :class:`LsdjaxError` naming it.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


class LsdjaxError(Exception):
    """Base class of the errors lsdjax raises on purpose."""


class ParameterError(LsdjaxError, ValueError):
    """A parameter or configuration value is missing, malformed or outside its physical range."""


class SolverError(LsdjaxError, RuntimeError):
    """The ODE solver failed (step limit, non-finite state); the message names the run."""


def os_reason(err: OSError) -> str:
    """An OS failure in words, without its errno or the file it names ("read-only file system")."""
    text = err.strerror or str(err) or type(err).__name__
    return text[:1].lower() + text[1:]


def check_folder(path: "str | os.PathLike", flag: str = "--out") -> Path:
    """Make sure the output folder ``path`` exists and can be written; return it as a :class:`Path`.

    Creates the folder (and its parents) when missing, then writes and removes a probe file in
    it, so a command finds an unusable ``--out`` before any work.  Raises :class:`LsdjaxError`
    naming ``flag``, the path and the reason in words, e.g. ``--out /x: cannot write there
    (read-only file system)``; the probe's own (temporary) name never appears.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise LsdjaxError(f"{flag} {out}: is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise LsdjaxError(f"{flag} {out}: cannot create the folder ({os_reason(err)})") from None
    try:
        with tempfile.NamedTemporaryFile(dir=out, prefix=".lsdjax-probe-"):
            pass  # created and removed: the folder takes new files
    except OSError as err:
        raise LsdjaxError(f"{flag} {out}: cannot write there ({os_reason(err)})") from None
    return out
