"""Checks of the sweep's options, run before any sample is drawn or any folder touched.

Each check raises :class:`OptionError`, a :class:`~lsdjax.errors.ParameterError` that names the
option the way Python spells it (``batch=0: must be at least 1``) and keeps the option's name and
reason apart, so the command line can say the same with its flag (``--batch 0: ...``).
"""

from __future__ import annotations

import difflib
import math
import numbers
import os
from pathlib import Path

from ..errors import ParameterError


# How a reason names another option: ``{token}`` in a reason, spelt for Python or for the command line.
PYTHON_SPELLING = {"fresh": "fresh=True", "resume": "resume=True", "std_error": "dispersion='std_error'", "out_dir": "out_dir",
                   "process_count": "process_count"}
CLI_SPELLING = {"fresh": "--fresh", "resume": "--resume", "std_error": "--dispersion std_error", "out_dir": "--out",
                "process_count": "--process-count"}


def spell(reason: str, spelling: dict) -> str:
    """``reason`` with each ``{token}`` of ``spelling`` replaced (plain replacement: other braces stay)."""
    for token, text in spelling.items():
        reason = reason.replace("{" + token + "}", text)
    return reason


class OptionError(ParameterError):
    """An invalid option of :func:`lsdjax.sweep.sweep`: ``option`` (its keyword), ``value`` (as given),
    ``reason`` (what is wrong; may name other options as ``{token}``s of :data:`PYTHON_SPELLING`),
    ``key`` (the offending key of a mapping option such as ``limits``)."""

    def __init__(self, option: str, value, reason: str, key=None):
        self.option, self.value, self.reason, self.key = option, value, reason, key
        super().__init__(f"{option}={value!r}: {spell(reason, PYTHON_SPELLING)}")

    def for_cli(self, flag_and_value: str) -> str:
        """The message with the option as the command line spells it, e.g. ``"--batch 0: must be at least 1"``."""
        return f"{flag_and_value}: {spell(self.reason, CLI_SPELLING)}"


def integer(option: str, value, minimum: int) -> int:
    """``value`` as an ``int`` no smaller than ``minimum`` (bools and floats are refused: ``n=1e4`` is a typo)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise OptionError(option, value, "must be an integer")
    if value < minimum:
        raise OptionError(option, value, f"must be at least {minimum}")
    return int(value)


def number(option: str, value, lo: float = -math.inf, hi: float = math.inf) -> float:
    """``value`` as a finite ``float`` in ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
        raise OptionError(option, value, "must be a finite number")
    if not lo <= float(value) <= hi:
        raise OptionError(option, value, f"must be at least {lo:g}" if hi == math.inf else f"must lie in [{lo:g}, {hi:g}]")
    return float(value)


def positive_range(option: str, value) -> tuple[float, float]:
    """A sampling range ``(lo, hi)`` with ``0 < lo <= hi`` finite (``lo == hi`` fixes the value)."""
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise OptionError(option, value, "expected a pair (lo, hi)") from None
    for x in (lo, hi):
        if isinstance(x, bool) or not isinstance(x, numbers.Real) or not math.isfinite(float(x)):
            raise OptionError(option, value, "expected two finite numbers (lo, hi)")
    if not 0 < float(lo) <= float(hi):
        raise OptionError(option, value, "need 0 < lo <= hi")
    return float(lo), float(hi)


def choice(option: str, value, choices) -> str:
    """One of ``choices``."""
    if value not in choices:
        raise OptionError(option, value, f"choose one of {', '.join(choices)}")
    return value


def limits(value, aliases: dict, outputs) -> dict[str, float]:
    """``{name: limit}`` with every name an output of ``outputs`` or an alias of one, every limit finite."""
    if value is None:
        return {}
    if not hasattr(value, "items"):
        raise OptionError("limits", value, "expected a mapping {output name: limit}")
    known = sorted(aliases) + list(outputs)
    out = {}
    for key, lim in value.items():
        if aliases.get(key, key) not in outputs:
            near = difflib.get_close_matches(str(key), known, n=1)
            raise OptionError("limits", value, f"unknown output {key!r}" + (f" (did you mean {near[0]!r}?)" if near else "")
                              + f"; known names are {', '.join(known)}", key=key)
        if isinstance(lim, bool) or not isinstance(lim, numbers.Real) or not math.isfinite(float(lim)):
            raise OptionError("limits", value, f"the limit of {key!r}, {lim!r}, is not a finite number", key=key)
        out[str(key)] = float(lim)
    return out


def out_dir(value) -> Path | None:
    """``None`` or a folder path that is a folder or can be made one (checked without creating it)."""
    if value is None:
        return None
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise OptionError("out_dir", str(value), "exists and is not a folder")
    parent = path
    while not parent.exists():  # the nearest existing ancestor must let us create the rest
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise OptionError("out_dir", str(value), f"{parent} is not a writable folder")
    return path
