"""Content checks of one test's columns, shared by the reader and the writer.

Both sides call the same functions so that a dataset the writer accepts is
one the reader accepts, with the same message for the same fault.  Rows are
numbered as lines of the CSV file: the header is line 1, the first sample
line 2.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ._errors import RecordingError

__all__ = [
    "QS_COLUMNS",
    "DROP_PREFIXES",
    "RATE_TOLERANCE",
    "MIN_STROKE_M",
    "MAX_ABS_FORCE_N",
    "DropLayout",
    "check_quasi_static_header",
    "check_drop_header",
    "check_values",
]

#: Required columns of a quasi-static file.
QS_COLUMNS = ("time_s", "stroke_m", "force_N")
#: Per-damper channel prefixes of a drop file (column ``f"{prefix}_{k}"``).
DROP_PREFIXES = ("stroke_m", "main_force_N", "aux_force_N")
#: Largest allowed relative deviation of the sample rate (1 %).
RATE_TOLERANCE = 0.01
#: Stroke below this is physically impossible (1 mm beyond full extension).
MIN_STROKE_M = -1e-3
#: Largest physically possible magnitude of a force channel (1 MN).
MAX_ABS_FORCE_N = 1e6

_DAMPER_COLUMN = re.compile(r"(stroke_m|main_force_N|aux_force_N)_(\d+)")


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def check_quasi_static_header(names: Sequence[str], file: str) -> list[str]:
    """Check the columns of a quasi-static file; return the extra column names."""
    for req in QS_COLUMNS:
        if req not in names:
            hint = ""
            for n in names:
                if n.lower() == req.lower():
                    hint = f" (found {n!r}: names are case-sensitive)"
                    break
                if n.startswith(req + "_"):
                    hint = f" (found {n!r}: quasi_static columns have no damper suffix)"
                    break
            raise RecordingError(
                file,
                "line 1 (header)",
                f"missing column {req!r}; a quasi_static file needs {', '.join(QS_COLUMNS)}{hint}",
            )
    return [n for n in names if n not in QS_COLUMNS]


@dataclass
class DropLayout:
    """Which column of a drop file holds which channel."""

    stroke_m: dict[int, str] = field(default_factory=dict)
    main_force_N: dict[int, str] = field(default_factory=dict)
    aux_force_N: dict[int, str] = field(default_factory=dict)
    accel: bool = False
    extra: list[str] = field(default_factory=list)


def check_drop_header(names: Sequence[str], dampers: Sequence[int], file: str) -> DropLayout:
    """Check the columns of a drop file against its manifest ``dampers``.

    ``time_s`` and at least one ``stroke_m_k`` are required; a per-damper
    column of a damper not in ``dampers`` is an error, and so is a listed
    damper with no column at all.  Damper numbers are written in decimal
    without leading zeros.  Other columns are extra (kept, ignored).
    """
    if "time_s" not in names:
        raise RecordingError(file, "line 1 (header)", "missing column 'time_s'")
    listed = list(dampers)
    layout = DropLayout()
    for name in names:
        if name == "time_s":
            continue
        if name == "accel_m_s2":
            layout.accel = True
            continue
        m = _DAMPER_COLUMN.fullmatch(name)
        if not m:
            layout.extra.append(name)
            continue
        prefix, digits = m.groups()
        k = int(digits)
        if k < 1 or str(k) != digits:
            raise RecordingError(
                file,
                f"line 1, column {name!r}",
                f"bad damper number {digits!r}: dampers are numbered 1, 2, ... without leading zeros",
            )
        if k not in listed:
            raise RecordingError(
                file,
                f"line 1, column {name!r}",
                f"column is for damper {k}, which is not in the manifest's dampers = {listed}",
            )
        getattr(layout, prefix)[k] = name
    for k in listed:
        if k not in layout.stroke_m and k not in layout.main_force_N and k not in layout.aux_force_N:
            raise RecordingError(
                file,
                "line 1 (header)",
                f"damper {k} is in the manifest's dampers = {listed} but the file has no column "
                f"for it (stroke_m_{k}, main_force_N_{k} or aux_force_N_{k})",
            )
    if not layout.stroke_m:
        hint = " (found 'stroke_m'; drop files name it stroke_m_<damper>)" if "stroke_m" in names else ""
        raise RecordingError(
            file,
            "line 1 (header)",
            f"no stroke column: a drop file needs at least one stroke_m_<damper> column{hint}",
        )
    return layout


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def check_values(
    file: str,
    kind: str,
    columns: Mapping[str, np.ndarray],
    sample_rate_hz: float,
) -> None:
    """Check the samples of one test (column name -> 1-D float64 array).

    In order: at least two samples; every value finite; ``time_s`` strictly
    increasing; the sample rate (``drop``: every step uniform at
    ``sample_rate_hz`` within 1 %; ``quasi_static``: the mean rate within
    1 %); stroke columns not below -1 mm; force columns (``force_N``,
    ``main_force_N_k``, ``aux_force_N_k``) not beyond 1 MN in magnitude.
    """
    t = columns["time_s"]
    n = t.shape[0]
    if n == 0:
        raise RecordingError(file, "line 2", "no data rows: the file has only a header")
    if n < 2:
        raise RecordingError(
            file, "line 3", "only one data row; at least two samples are needed to check time and sample rate"
        )
    for name, a in columns.items():
        i = _first(~np.isfinite(a))
        if i is not None:
            what = "NaN is not a sample value" if np.isnan(a[i]) else "infinity is not a sample value"
            raise RecordingError(file, f"line {i + 2}, column {name!r}", what)

    dt = np.diff(t)
    i = _first(~(dt > 0))
    if i is not None:
        raise RecordingError(
            file,
            f"line {i + 3}, column 'time_s'",
            f"time not strictly increasing: {float(t[i + 1])!r} s follows {float(t[i])!r} s on line {i + 2}",
        )

    rate = float(sample_rate_hz)
    if kind == "drop":
        rel = np.abs(dt * rate - 1.0)
        i = _first(rel > RATE_TOLERANCE)
        if i is not None:
            raise RecordingError(
                file,
                f"line {i + 3}, column 'time_s'",
                f"time step of {_fmt(dt[i])} s from line {i + 2} ({_fmt(1.0 / dt[i])} Hz) is "
                f"{100 * rel[i]:.3g} % off the manifest's sample_rate_hz = {_fmt(rate)} "
                f"(step {_fmt(1.0 / rate)} s; limit 1 %)",
            )
    else:
        mean_rate = (n - 1) / float(t[-1] - t[0])
        rel = abs(mean_rate / rate - 1.0)
        if not rel <= RATE_TOLERANCE:
            raise RecordingError(
                file,
                "column 'time_s'",
                f"mean sample rate {_fmt(mean_rate)} Hz ({n} rows over {_fmt(float(t[-1] - t[0]))} s) "
                f"is {100 * rel:.3g} % off the manifest's sample_rate_hz = {_fmt(rate)} (limit 1 %)",
            )

    for name, a in columns.items():
        if kind == "drop":
            m = _DAMPER_COLUMN.fullmatch(name)
            channel = m.group(1) if m else None
        else:
            channel = name if name in ("stroke_m", "force_N") else None
        if channel == "stroke_m":
            i = _first(a < MIN_STROKE_M)
            if i is not None:
                raise RecordingError(
                    file,
                    f"line {i + 2}, column {name!r}",
                    f"stroke {float(a[i])!r} m is physically impossible: more than 1 mm beyond full "
                    "extension (stroke is 0 at full extension, positive in compression)",
                )
        elif channel is not None:  # force_N, main_force_N, aux_force_N
            i = _first(np.abs(a) > MAX_ABS_FORCE_N)
            if i is not None:
                raise RecordingError(
                    file,
                    f"line {i + 2}, column {name!r}",
                    f"force {float(a[i])!r} N is physically impossible (beyond 1 MN); check the units",
                )
