"""Exceptions of :mod:`lsdjax.data`.

Every way a dataset can break the exchange format (``shared/DATA_FORMAT.md``,
version 1) is reported as one exception type, :class:`RecordingError`, so a
caller needs a single ``except`` clause and a test engineer always gets the
same three facts: which file, where in it, and what is wrong.

Both are :class:`lsdjax.LsdjaxError` subclasses (:mod:`lsdjax.errors`, no JAX).
Signal-preparation helpers (:mod:`lsdjax.data._prep`) raise
:class:`PrepError`, a :class:`ValueError`, for arguments they cannot use.
"""

from __future__ import annotations

from ..errors import LsdjaxError

__all__ = ["RecordingError", "PrepError"]


class RecordingError(LsdjaxError):
    """A dataset (or a record about to be written) breaks the exchange format.

    Attributes
    ----------
    file:
        The file at fault, as named inside the dataset folder
        (``"manifest.toml"``, ``"qs_d1.csv"``, ``"truth.toml"``).
    where:
        The place in that file, e.g. ``"line 17, column 'force_N'"`` or
        ``"[[tests]] #2 key 'speed_m_s'"``; ``""`` when the whole file is at
        fault (missing, unreadable, not UTF-8).
    what:
        What is wrong, in words a test engineer understands.

    ``str(err)`` joins the three: ``"qs_d1.csv, line 17, column 'force_N':
    empty cell"``; it is always one line.
    """

    def __init__(self, file: str, where: str, what: str) -> None:
        self.file = str(file)
        self.where = str(where)
        self.what = str(what)
        super().__init__(self.file, self.where, self.what)

    def __str__(self) -> str:
        head = f"{self.file}, {self.where}" if self.where else self.file
        text = f"{head}: {self.what}"
        # One line, always: a message must fit a terminal row of the CLI.
        return " ".join(text.split("\n"))

    def __repr__(self) -> str:
        return f"RecordingError(file={self.file!r}, where={self.where!r}, what={self.what!r})"

    def __reduce__(self):  # keep pickling (multiprocessing) working
        return (type(self), (self.file, self.where, self.what))


class PrepError(LsdjaxError, ValueError):
    """Arguments that signal preparation (smoothing, RRMS) cannot use."""
