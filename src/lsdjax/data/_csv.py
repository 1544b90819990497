"""Strict, fast reading of one numeric CSV file of the exchange format.

The file must be UTF-8 (an initial byte-order mark is accepted), with a
header row of unique, non-empty column names and then one row per sample,
every cell a finite decimal number (``1``, ``-2.5``, ``.5``, ``1e-3``;
surrounding spaces allowed).  Line ends may be ``\\n``, ``\\r\\n`` or ``\\r``;
blank lines are allowed only at the very end.  Nothing is repaired: the first
offence raises :class:`~lsdjax.data.RecordingError` naming the line (1 = the
header) and the column.

Speed: the cells of the whole file are converted by one numpy call.  Only if
that fails is the file scanned cell by cell, and then only to find the
offending cell for the message.
"""

from __future__ import annotations

import csv
import math
import re

import numpy as np

from ._errors import RecordingError

__all__ = ["decode_text", "parse_csv", "cell_problem"]

# Any character that cannot occur in a plain decimal number or a separator.
_FOREIGN_CHAR = re.compile(r"[^0-9eE+\-., \t\n]")
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NAN = {"nan", "+nan", "-nan", "nan(ind)", "-nan(ind)", "#nan", "na", "n/a", "#n/a"}
_INF = {"inf", "+inf", "-inf", "infinity", "+infinity", "-infinity", "1.#inf", "-1.#inf"}


def decode_text(raw: bytes, file: str) -> str:
    """Decode ``raw`` as strict UTF-8 (optional BOM) or raise RecordingError
    naming the line of the first bad byte."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        bad = raw[exc.start : exc.start + 1].hex()
        hint = ""
        if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
            hint = " (it looks like UTF-16)"
        raise RecordingError(
            file,
            f"line {line}",
            f"not UTF-8 text: byte 0x{bad} at byte offset {exc.start}{hint}; save the file as UTF-8",
        ) from None


def cell_problem(cell: str) -> str | None:
    """Why ``cell`` is not a valid sample, or ``None`` if it is one."""
    s = cell.strip()
    if not s:
        return "empty cell"
    if _NUMBER.fullmatch(s):
        if not math.isfinite(float(s)):
            return f"number {s!r} is too large for a 64-bit float (it would be infinity)"
        return None
    low = s.lower()
    if low in _NAN:
        return f"NaN ({s!r}) is not a sample value; a sample that was not recorded must not be in the file"
    if low in _INF:
        return f"infinity ({s!r}) is not a sample value"
    shown = s if len(s) <= 40 else s[:37] + "..."
    return f"not a number: {shown!r}"


def _split_line(line: str, quoted: bool) -> list[str]:
    if not quoted:
        return line.split(",")
    try:
        return next(csv.reader([line], strict=True))
    except (csv.Error, StopIteration) as exc:
        raise ValueError(str(exc)) from None


def _header(line: str, file: str) -> list[str]:
    try:
        names = [n.strip() for n in _split_line(line, '"' in line)]
    except ValueError as exc:
        raise RecordingError(file, "line 1", f"header row is not valid CSV ({exc})") from None
    if names == [""]:
        raise RecordingError(file, "line 1", "empty header row: the first line must name the columns")
    seen: dict[str, int] = {}
    for j, name in enumerate(names, start=1):
        if not name:
            raise RecordingError(file, f"line 1, column {j}", "empty column name in the header")
        if name in seen:
            raise RecordingError(
                file,
                f"line 1, column {name!r}",
                f"duplicated column (header columns {seen[name]} and {j} have the same name)",
            )
        seen[name] = j
    return names


def _locate(rows: list[str], names: list[str], quoted: bool, file: str) -> None:
    """Scan cell by cell and raise for the first bad cell (slow path)."""
    for i, line in enumerate(rows):
        try:
            cells = _split_line(line, quoted)
        except ValueError as exc:
            raise RecordingError(file, f"line {i + 2}", f"row is not valid CSV ({exc})") from None
        if len(cells) != len(names):
            raise RecordingError(
                file,
                f"line {i + 2}",
                f"{len(cells)} cells, but the header has {len(names)} columns",
            )
        for name, cell in zip(names, cells):
            why = cell_problem(cell)
            if why:
                raise RecordingError(file, f"line {i + 2}, column {name!r}", why)


def parse_csv(text: str, file: str) -> tuple[list[str], np.ndarray]:
    """Parse the text of one CSV file.

    Returns the stripped column names and a C-ordered ``(rows, columns)``
    float64 array.  Raises RecordingError for: an empty file or header, an
    empty or duplicated column name, no data rows, a blank line between rows,
    a row with the wrong number of cells, an empty or non-numeric cell, NaN
    or infinity (also a number that overflows to infinity).
    """
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    if not text.strip():
        raise RecordingError(file, "", "the file is empty; it needs a header row and data rows")
    head, _, body = text.partition("\n")
    names = _header(head, file)
    rows = body.rstrip(" \t\n").split("\n") if body.strip(" \t\n") else []
    if not rows:
        raise RecordingError(file, "line 2", "no data rows: the file has only a header")
    ncols = len(names)
    quoted = '"' in body
    sep = ncols - 1
    for i, line in enumerate(rows):
        if not quoted and line.count(",") != sep:
            if not line.strip():
                raise RecordingError(file, f"line {i + 2}", "blank line between data rows")
            raise RecordingError(
                file,
                f"line {i + 2}",
                f"{line.count(',') + 1} cells, but the header has {ncols} columns",
            )
    if quoted:
        _locate(rows, names, quoted, file)  # raises or proves every cell fine
        cells = [c for line in rows for c in _split_line(line, True)]
    else:
        flat = "\n".join(rows)
        if _FOREIGN_CHAR.search(flat):
            _locate(rows, names, quoted, file)
        cells = flat.replace("\n", ",").split(",")
    try:
        data = np.array(cells, dtype=np.float64)
    except (ValueError, TypeError, OverflowError):
        _locate(rows, names, quoted, file)
        raise RecordingError(file, "", "could not parse the numbers") from None  # not reached
    data = data.reshape(len(rows), ncols)
    if not np.isfinite(data).all():
        _locate(rows, names, quoted, file)
        i, j = np.argwhere(~np.isfinite(data))[0]
        raise RecordingError(file, f"line {i + 2}, column {names[j]!r}", "not a finite number")
    return names, data
