"""``import_raw``: turn a test rig's CSV exports into an lsd-recordings/1 dataset.

A mapping file (TOML, ``format = "lsd-import-map/1"``, documented in
``docs/data_import.md``) says, per test, which raw CSV file(s) hold it, what
kind of test it is (with the manifest keys the exchange format requires), how
to find time zero, the uniform sample rate to write, and for every channel the
source column, its unit or scale factor, its offset and sign convention and
its leg.  Every channel is converted to SI as

    value_SI = sign * factor * (raw - offset)

(``offset`` in the raw unit, ``factor`` from ``unit`` or ``scale``), time is
shifted so that ``t = 0`` is the release of a drop (or the start of a
quasi-static cycle), and every record is resampled onto the uniform grid
``t_k = k / rate_hz``, ``k = 0, 1, ...``:

* a record sampled faster than ``rate_hz`` is interpolated (cubic or linear)
  onto a uniform grid at an integer multiple ``m * rate_hz`` of the output
  rate (at least the raw rate), low-passed there by a zero-phase
  (linear-phase, applied centred) Kaiser-window FIR filter whose pass band
  ends at ``cutoff_fraction`` of the new Nyquist frequency and which is
  at least 60 dB down from the new Nyquist frequency on, and then every
  ``m``-th sample is kept;
* a record sampled at (within 1 %) or below ``rate_hz`` is interpolated onto
  the output grid directly (copied when its samples already lie on it).

Nothing is written until every test has been read, converted and checked;
the dataset is then written by :func:`lsdjax.data.write_dataset` (atomic:
no partial dataset is ever left) with ``import_report.md`` inside it (the
reader reads only the manifest and the files its tests name, so the report
does not disturb ``python -m lsdjax.data check``).

Faults of the map are :class:`ImportMapError` (a
:class:`~lsdjax.data.RecordingError`) naming the map file, the test or layout
and the key; faults of a raw file (bad cells, time not strictly increasing)
are :class:`~lsdjax.data.RecordingError` naming the raw file, the line and the
column.
"""

from __future__ import annotations

import csv
import difflib
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any

import numpy as np

from ._checks import MAX_ABS_FORCE_N, MIN_STROKE_M, RATE_TOLERANCE
from ._csv import cell_problem, decode_text
from ._errors import RecordingError
from ._manifest import parse_toml
from ._reader import read_bytes
from ._records import DropTest, QuasiStaticTest, default_file_name
from ._writer import check_target, write_dataset

__all__ = [
    "MAP_FORMAT",
    "REPORT",
    "STANDARD_GRAVITY_M_S2",
    "ImportMapError",
    "ImportResult",
    "import_raw",
]

#: The ``format`` a mapping file must declare.
MAP_FORMAT = "lsd-import-map/1"
#: Name of the import report written inside the output dataset folder.
REPORT = "import_report.md"
#: Standard gravity (m/s^2): the factor of the unit ``g``.
STANDARD_GRAVITY_M_S2 = 9.80665
#: Stop-band attenuation of the anti-alias filter (dB), reached at the new Nyquist frequency.
STOPBAND_DB = 60.0
#: Default end of the anti-alias filter's pass band, as a fraction of the new Nyquist frequency.
DEFAULT_CUTOFF_FRACTION = 0.8
#: Default length of the centred moving mean that smooths the acceleration for release detection (s).
DEFAULT_RELEASE_WINDOW_S = 0.002
#: Default level whose first downward crossing marks the release: half-way from rest (0) to free fall (-g).
DEFAULT_RELEASE_LEVEL_M_S2 = -0.5 * STANDARD_GRAVITY_M_S2
#: Legs of the vehicle: a drop channel's ``leg`` must be one of these.
LEGS = (1, 2, 3, 4)

# Units a channel may name, by dimension: unit -> factor to the SI unit of that dimension.
_UNITS: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "min": 60.0},
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "in": 0.0254},
    "force": {"N": 1.0, "daN": 10.0, "kN": 1e3, "lbf": 4.4482216152605},
    "acceleration": {"m/s2": 1.0, "m/s^2": 1.0, "g": STANDARD_GRAVITY_M_S2},
}
_SI_UNIT = {"time": "s", "length": "m", "force": "N", "acceleration": "m/s2"}
# Units of a raw signal (not of a physical quantity): they need a calibration ``scale``.
_SIGNAL_UNITS = ("V", "mV", "counts")

# Channel quantities per test kind: quantity -> (dimension, output column template).
_QUANTITIES: dict[str, dict[str, tuple[str, str]]] = {
    "drop": {
        "stroke": ("length", "stroke_m_{leg}"),
        "main_force": ("force", "main_force_N_{leg}"),
        "aux_force": ("force", "aux_force_N_{leg}"),
        "accel": ("acceleration", "accel_m_s2"),
    },
    "quasi_static": {"stroke": ("length", "stroke_m"), "force": ("force", "force_N")},
}

_TOP_KEYS = ("format", "name", "description", "synthetic", "layouts", "tests")
_SHARED_KEYS = ("time", "zero", "channels", "rate_hz", "duration_s", "interpolation", "cutoff_fraction", "csv")
_TEST_KEYS = ("id", "kind", "file", "files", "out_file", "layout", *_SHARED_KEYS, "temperature_K", "notes", "repeat")
_KIND_KEYS = {"drop": ("condition", "drop_height_m"), "quasi_static": ("damper", "speed_m_s")}
_TIME_KEYS = ("column", "unit", "scale")
_CHANNEL_KEYS = ("quantity", "leg", "column", "file", "unit", "scale", "offset", "sign")
_ZERO_RULES = ("trigger", "offset_s", "detect")
_ZERO_KEYS = {
    "trigger": ("trigger", "threshold", "edge", "file"),
    "offset_s": ("offset_s",),
    "detect": ("detect", "level_m_s2", "window_s"),
}
_CSV_KEYS = ("delimiter", "skip_rows", "skip_after_header")
_INTERPOLATIONS = ("cubic", "linear")


class ImportMapError(RecordingError):
    """A mapping file that is broken or ambiguous, or that does not fit the raw files it names.

    ``file`` is the map file as given, ``where`` the table and key at fault, e.g.
    ``"[[tests]] #2 (id 'drop-c1'), channels #3, key 'unit'"``, ``what`` what is wrong
    (with the nearest valid name for a misspelt key or unit, the columns present for a
    missing column).  It is a :class:`~lsdjax.data.RecordingError`, so one ``except``
    clause catches every fault of an import.
    """


@dataclass(frozen=True)
class ImportResult:
    """What :func:`import_raw` wrote: the dataset folder, the import report's text and the records."""

    path: Path
    report: str
    tests: tuple[QuasiStaticTest | DropTest, ...]


# --------------------------------------------------------------------------
# locations in the map, for error messages
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class _At:
    """A place in the map file: the file as given and a chain of table labels."""

    file: str
    scope: str = ""

    def sub(self, label: str) -> _At:
        """The place ``label`` inside this one (a sub-table or an array entry)."""
        return _At(self.file, f"{self.scope}, {label}" if self.scope else label)

    def where(self, key: str | None) -> str:
        """The ``where`` of an error at ``key`` of this table (the table itself when ``None``)."""
        if key is None:
            return self.scope
        return f"{self.scope}, key {key!r}" if self.scope else f"key {key!r}"

    def error(self, what: str, key: str | None = None) -> ImportMapError:
        """An :class:`ImportMapError` at ``key`` of this table."""
        return ImportMapError(self.file, self.where(key), what)


def _nearest(word: str, valid: Sequence[str]) -> str:
    """`` (did you mean 'x'?)`` for the valid name closest to ``word``, or ``""``."""
    lower = {v.lower(): v for v in valid}
    if word.lower() in lower:
        return f" (did you mean {lower[word.lower()]!r}? names are case-sensitive)"
    close = difflib.get_close_matches(word, list(valid), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _type_name(v: Any) -> str:
    """The TOML type of ``v`` in words, for messages."""
    return {bool: "a boolean", int: "an integer", float: "a float", str: "a string",
            list: "an array", dict: "a table"}.get(type(v), type(v).__name__)


def _check_keys(table: Mapping[str, Any], allowed: Sequence[str], at: _At, *, elsewhere: Mapping[str, str] = {}) -> None:
    """Refuse a key of ``table`` not in ``allowed``; ``elsewhere`` maps keys that belong to
    another kind of table to a phrase saying where they belong."""
    for key in table:
        if key in allowed:
            continue
        if key in elsewhere:
            raise at.error(f"key {key!r} {elsewhere[key]}", key)
        raise at.error(f"unknown key {key!r}{_nearest(key, allowed)}; valid keys here: {', '.join(allowed)}", key)


def _get_str(table: Mapping[str, Any], key: str, at: _At, *, required: bool = False,
             choices: Sequence[str] | None = None) -> str | None:
    """The string at ``key`` (``None`` when absent and not required); non-empty, one of ``choices``."""
    if key not in table:
        if required:
            raise at.error("required key missing", key)
        return None
    v = table[key]
    if not isinstance(v, str):
        raise at.error(f"{key} must be a string, got {_type_name(v)} {v!r}", key)
    if not v.strip():
        raise at.error(f"{key} must not be empty", key)
    if choices is not None and v not in choices:
        raise at.error(f"{v!r} is not one of {', '.join(map(repr, choices))}{_nearest(v, choices)}", key)
    return v


def _get_int(table: Mapping[str, Any], key: str, at: _At, *, required: bool = False) -> int | None:
    """The TOML integer at ``key`` (not a float, not a boolean)."""
    if key not in table:
        if required:
            raise at.error("required key missing", key)
        return None
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise at.error(f"{key} must be an integer, got {_type_name(v)} {v!r}", key)
    return v


def _get_num(table: Mapping[str, Any], key: str, at: _At, *, required: bool = False,
             positive: bool = False) -> float | None:
    """The finite TOML number at ``key`` as a float (positive when asked)."""
    if key not in table:
        if required:
            raise at.error("required key missing", key)
        return None
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise at.error(f"{key} must be a number, got {_type_name(v)} {v!r}", key)
    x = float(v)
    if not math.isfinite(x):
        raise at.error(f"{key} must be finite, got {v!r}", key)
    if positive and not x > 0:
        raise at.error(f"{key} must be positive, got {v!r}", key)
    return x


def _get_table(table: Mapping[str, Any], key: str, at: _At) -> dict[str, Any] | None:
    """The sub-table at ``key`` (``None`` when absent)."""
    if key not in table:
        return None
    v = table[key]
    if not isinstance(v, dict):
        raise at.error(f"{key} must be a table, got {_type_name(v)} {v!r}", key)
    return v


def _relative_file(name: str, at: _At, key: str) -> str:
    """``name`` as a relative POSIX path that stays inside its folder, or an error."""
    p = PurePosixPath(name)
    if p.is_absolute() or PureWindowsPath(name).is_absolute() or ".." in p.parts or "\\" in name:
        raise at.error(f"{name!r} must be a relative path inside its folder (no '..', no absolute path)", key)
    return p.as_posix()


# --------------------------------------------------------------------------
# the parsed map
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class _Conversion:
    """``value_SI = sign * factor * (raw - offset)``; ``label`` says how ``factor`` was given."""

    factor: float
    offset: float = 0.0
    sign: int = 1
    label: str = ""
    unit: str | None = None

    def apply(self, raw: np.ndarray) -> np.ndarray:
        """The SI values of ``raw`` (a new float64 array)."""
        return self.sign * self.factor * (np.asarray(raw, dtype=np.float64) - self.offset)

    def describe(self, si_unit: str) -> str:
        """The conversion in words, e.g. ``"-1 × 0.001 m/mm × (raw - 60.12)"``."""
        text = f"{self.factor:.6g} {self.label}"
        if self.offset:
            text = f"{text} × (raw − {self.offset:g})"
        else:
            text = f"{text} × raw"
        return f"−{text}" if self.sign < 0 else text


@dataclass(frozen=True)
class _Channel:
    """One mapped channel: its output column, where it comes from and how it is converted."""

    name: str
    quantity: str
    dimension: str
    leg: int | None
    column: str
    file: str | None
    conversion: _Conversion
    at: _At


@dataclass(frozen=True)
class _Zero:
    """The time-zero rule of a test: ``rule`` is ``"trigger"``, ``"offset_s"``, ``"detect"``
    or ``"first"`` (a quasi-static test without a rule: its first sample)."""

    rule: str
    at: _At
    column: str | None = None
    file: str | None = None
    threshold: float = 0.0
    edge: str = "rising"
    offset_s: float = 0.0
    level_m_s2: float = DEFAULT_RELEASE_LEVEL_M_S2
    window_s: float = DEFAULT_RELEASE_WINDOW_S


@dataclass(frozen=True)
class _CsvOptions:
    """How a raw file is laid out: the cell delimiter, lines before the header, lines between
    the header and the first data row (e.g. a row of units)."""

    delimiter: str = ","
    skip_rows: int = 0
    skip_after_header: int = 0


@dataclass(frozen=True)
class _TestSpec:
    """One checked ``[[tests]]`` table, with its layout merged in."""

    index: int
    id: str
    kind: str
    at: _At
    files: tuple[str, ...]
    out_file: str
    rate_hz: float
    duration_s: float | None
    time_column: str
    time_conversion: _Conversion
    zero: _Zero
    channels: tuple[_Channel, ...]
    interpolation: str
    cutoff_fraction: float
    csv: _CsvOptions
    meta: dict[str, Any]
    key_at: dict[str, _At] = field(default_factory=dict)


@dataclass(frozen=True)
class _Map:
    """A checked mapping file."""

    file: str
    name: str
    description: str
    synthetic: bool
    tests: tuple[_TestSpec, ...]


def _parse_conversion(table: Mapping[str, Any], dimension: str, at: _At, *, offset_and_sign: bool) -> _Conversion:
    """The unit/scale (and, for channels, offset and sign) of one column.

    ``unit`` names a unit of ``dimension`` (its factor is fixed; a ``scale`` given as well
    must equal it) or a signal unit (``V``, ``mV``, ``counts``), which needs ``scale``
    (SI units per raw unit); ``scale`` alone is the factor.  One of them is required.
    """
    unit = _get_str(table, "unit", at)
    scale = _get_num(table, "scale", at)
    if scale is not None and not scale > 0:
        raise at.error(f"scale must be positive (SI units per raw unit), got {table['scale']!r}; "
                       "flip the direction with sign = -1", "scale")
    si = _SI_UNIT[dimension]
    units = _UNITS[dimension]
    if unit is None and scale is None:
        raise at.error(f"give unit (one of {', '.join(units)}; or a signal unit {', '.join(_SIGNAL_UNITS)} "
                       f"with scale) or scale ({si} per raw unit)")
    if unit is None:
        factor, label = float(scale), f"{si}/raw unit"  # type: ignore[arg-type]
    elif unit in units:
        factor, label = units[unit], f"{si}/{unit}"
        if scale is not None and not math.isclose(scale, factor, rel_tol=1e-9):
            raise at.error(f"unit {unit!r} and scale = {table['scale']!r} disagree: {unit!r} means scale = "
                           f"{factor:g} {si} per {unit}; give one of them (scale alone for a calibration)", "scale")
    elif unit in _SIGNAL_UNITS:
        if scale is None:
            raise at.error(f"unit {unit!r} is a signal unit: give scale, the calibration in {si} per {unit}", "unit")
        factor, label = float(scale), f"{si}/{unit}"
    else:
        for dim, table_of in _UNITS.items():
            if unit in table_of:
                raise at.error(f"unit {unit!r} is a {dim} unit, but this column needs a {dimension} unit "
                               f"({', '.join(units)})", "unit")
        known = [*units, *_SIGNAL_UNITS]
        raise at.error(f"unknown unit {unit!r}{_nearest(unit, known)}; {dimension} units: {', '.join(units)}; "
                       f"signal units (with scale): {', '.join(_SIGNAL_UNITS)}", "unit")
    if not offset_and_sign:
        return _Conversion(factor=factor, label=label, unit=unit)
    offset = _get_num(table, "offset", at)
    sign = _get_int(table, "sign", at)
    if sign is not None and sign not in (1, -1):
        raise at.error(f"sign must be 1 or -1, got {sign!r}", "sign")
    return _Conversion(factor=factor, offset=offset or 0.0, sign=sign or 1, label=label, unit=unit)


def _parse_channels(entries: list[Any], kind: str, at_of: list[_At], files: tuple[str, ...]) -> tuple[_Channel, ...]:
    """The channel tables of a test (layout's first), checked and each with its output name."""
    quantities = _QUANTITIES[kind]
    channels: list[_Channel] = []
    seen: dict[str, _At] = {}
    for entry, at in zip(entries, at_of):
        if not isinstance(entry, dict):
            raise at.error(f"each channel must be a table, got {_type_name(entry)} {entry!r}")
        _check_keys(entry, _CHANNEL_KEYS, at)
        quantity = _get_str(entry, "quantity", at, required=True, choices=tuple(quantities))
        assert quantity is not None
        dimension, template = quantities[quantity]
        per_leg = "{leg}" in template
        leg = _get_int(entry, "leg", at)
        if per_leg:
            if leg is None:
                raise at.error(f"required key missing: a {quantity} channel of a drop test names its leg "
                               f"({', '.join(map(str, LEGS))})", "leg")
            if leg not in LEGS:
                raise at.error(f"leg {leg} is outside {LEGS[0]}-{LEGS[-1]}: the vehicle has legs "
                               f"{', '.join(map(str, LEGS))}", "leg")
        elif leg is not None:
            what = ("the body acceleration belongs to no leg" if quantity == "accel"
                    else "a quasi_static test's channels have no leg: the test's damper key says which damper")
            raise at.error(f"key 'leg' does not belong here: {what}", "leg")
        column = _get_str(entry, "column", at, required=True)
        assert column is not None
        file = _get_str(entry, "file", at)
        if file is not None and file not in files:
            raise at.error(f"file {file!r} is not one of this test's files ({', '.join(map(repr, files))})", "file")
        name = template.format(leg=leg)
        if name in seen:
            raise at.error(f"channel {name} is mapped twice (also {seen[name].scope}); map each channel once", "quantity")
        seen[name] = at
        conversion = _parse_conversion(entry, dimension, at, offset_and_sign=True)
        channels.append(_Channel(name=name, quantity=quantity, dimension=dimension, leg=leg, column=column,
                                 file=file, conversion=conversion, at=at))
    return tuple(channels)


def _parse_zero(table: dict[str, Any] | None, kind: str, at: _At, has_accel: bool, files: tuple[str, ...]) -> _Zero:
    """The time-zero rule: exactly one of ``trigger``, ``offset_s``, ``detect`` (a quasi-static
    test may give none: its first sample is then t = 0)."""
    if table is None or not table:
        if kind == "drop":
            raise at.error("a drop test needs a time-zero rule (t = 0 is the release): "
                           "zero = { trigger = COLUMN, threshold = X }, { offset_s = X } or { detect = \"release\" }",
                           "zero")
        return _Zero(rule="first", at=at)
    zat = at.sub("zero")
    rules = [r for r in _ZERO_RULES if r in table]
    all_keys = tuple(dict.fromkeys(k for ks in _ZERO_KEYS.values() for k in ks))
    if len(rules) > 1:
        raise zat.error(f"two time-zero rules at once ({' and '.join(rules)}): give exactly one of "
                        f"{', '.join(_ZERO_RULES)}", rules[1])
    if not rules:
        _check_keys(table, all_keys, zat)
        raise zat.error(f"no time-zero rule: give exactly one of {', '.join(_ZERO_RULES)}")
    rule = rules[0]
    belongs = {k: f"belongs with {r!r}, not with {rule!r}" for r, ks in _ZERO_KEYS.items() if r != rule for k in ks}
    _check_keys(table, _ZERO_KEYS[rule], zat, elsewhere=belongs)
    if rule == "trigger":
        column = _get_str(table, "trigger", zat, required=True)
        threshold = _get_num(table, "threshold", zat)
        if threshold is None:
            raise zat.error("required key missing: a trigger needs the threshold its column crosses at t = 0 "
                            "(in the column's raw unit)", "threshold")
        edge = _get_str(table, "edge", zat, choices=("rising", "falling")) or "rising"
        file = _get_str(table, "file", zat)
        if file is not None and file not in files:
            raise zat.error(f"file {file!r} is not one of this test's files ({', '.join(map(repr, files))})", "file")
        return _Zero(rule="trigger", at=zat, column=column, file=file, threshold=threshold, edge=edge)
    if rule == "offset_s":
        return _Zero(rule="offset_s", at=zat, offset_s=_get_num(table, "offset_s", zat, required=True))  # type: ignore[arg-type]
    _get_str(table, "detect", zat, required=True, choices=("release",))
    if kind != "drop":
        raise zat.error("detect = \"release\" finds the release of a drop; a quasi_static test uses "
                        "offset_s, trigger or no rule (its first sample)", "detect")
    if not has_accel:
        raise zat.error("detect = \"release\" needs the body acceleration: map an accel channel", "detect")
    level = _get_num(table, "level_m_s2", zat)
    if level is not None and not -STANDARD_GRAVITY_M_S2 < level < 0:
        raise zat.error(f"level_m_s2 must lie between free fall (-{STANDARD_GRAVITY_M_S2}) and rest (0), "
                        f"got {level!r}", "level_m_s2")
    window = _get_num(table, "window_s", zat, positive=True)
    return _Zero(rule="detect", at=zat, level_m_s2=DEFAULT_RELEASE_LEVEL_M_S2 if level is None else level,
                 window_s=DEFAULT_RELEASE_WINDOW_S if window is None else window)


def _parse_csv_options(table: dict[str, Any] | None, at: _At) -> _CsvOptions:
    """The ``csv`` table: ``delimiter`` (one character), ``skip_rows``, ``skip_after_header`` (>= 0)."""
    if table is None:
        return _CsvOptions()
    cat = at.sub("csv")
    _check_keys(table, _CSV_KEYS, cat)
    delimiter = table.get("delimiter", ",")
    if not isinstance(delimiter, str) or len(delimiter) != 1 or delimiter in "\"\r\n.-+ " or delimiter.isalnum():
        raise cat.error(f"delimiter must be one character that cannot be part of a number, got {delimiter!r}",
                        "delimiter")
    skips = {}
    for key in ("skip_rows", "skip_after_header"):
        n = _get_int(table, key, cat)
        if n is not None and n < 0:
            raise cat.error(f"{key} must be 0 or more, got {n}", key)
        skips[key] = n or 0
    return _CsvOptions(delimiter=delimiter, **skips)


def _parse_test(index: int, table: Any, layouts: Mapping[str, dict[str, Any]], map_at: _At) -> _TestSpec:
    """One ``[[tests]]`` table, checked, with its layout's keys merged in."""
    at = map_at.sub(f"[[tests]] #{index}")
    if not isinstance(table, dict):
        raise at.error(f"each tests entry must be a table, got {_type_name(table)}")
    test_id = _get_str(table, "id", at, required=True)
    at = map_at.sub(f"[[tests]] #{index} (id {test_id!r})")
    kind = _get_str(table, "kind", at, required=True, choices=tuple(_KIND_KEYS))
    assert kind is not None and test_id is not None
    other = next(k for k in _KIND_KEYS if k != kind)
    _check_keys(table, (*_TEST_KEYS, *_KIND_KEYS[kind]), at,
                elsewhere={k: f"belongs to {other} tests, not to {kind} tests" for k in _KIND_KEYS[other]})

    # The layout's keys, each remembered with the place it came from (for messages).
    merged: dict[str, Any] = {}
    key_at: dict[str, _At] = {}
    layout_name = _get_str(table, "layout", at)
    lay_at: _At | None = None
    if layout_name is not None:
        if layout_name not in layouts:
            known = ", ".join(map(repr, layouts)) or "none"
            raise at.error(f"unknown layout {layout_name!r}{_nearest(layout_name, list(layouts))}; "
                           f"layouts of this map: {known}", "layout")
        lay_at = _At(map_at.file, f"[layouts.{layout_name}] (used by test {test_id!r})")
        for key, value in layouts[layout_name].items():
            merged[key] = value
            key_at[key] = lay_at
    for key in _SHARED_KEYS:
        if key in table:
            if key in merged and key != "channels":
                raise at.error(f"{key} is given both here and in layout {layout_name!r}; give it once", key)
            if key == "channels" and key in merged:
                continue  # concatenated below
            merged[key] = table[key]
            key_at[key] = at

    # Raw files.
    if "file" in table and "files" in table:
        raise at.error("give file (one raw file) or files (several), not both", "files")
    if "files" in table:
        files_v = table["files"]
        if not isinstance(files_v, list) or not files_v or not all(isinstance(f, str) and f.strip() for f in files_v):
            raise at.error("files must be a non-empty array of file names", "files")
        files = tuple(_relative_file(f, at, "files") for f in files_v)
        if len(set(files)) != len(files):
            raise at.error("a raw file is listed twice", "files")
    else:
        name = _get_str(table, "file", at)
        if name is None:
            raise at.error("required key missing: the raw file of this test (file = \"...\", or files = [...])", "file")
        files = (_relative_file(name, at, "file"),)
    out_file = _get_str(table, "out_file", at)
    out_file = _relative_file(out_file, at, "out_file") if out_file is not None else default_file_name(test_id)

    # Sampling.
    rate_at = key_at.get("rate_hz", at)
    if "rate_hz" not in merged:
        raise at.error("required key missing: the uniform sample rate to write (Hz)", "rate_hz")
    rate_hz = _get_num(merged, "rate_hz", rate_at, positive=True)
    duration_s = _get_num(merged, "duration_s", key_at.get("duration_s", at), positive=True)
    interpolation = _get_str(merged, "interpolation", key_at.get("interpolation", at), choices=_INTERPOLATIONS) or "cubic"
    cutoff = _get_num(merged, "cutoff_fraction", key_at.get("cutoff_fraction", at))
    if cutoff is not None and not 0.0 < cutoff < 1.0:
        raise key_at["cutoff_fraction"].error(f"cutoff_fraction must lie strictly between 0 and 1 (a fraction of "
                                              f"the new Nyquist frequency), got {cutoff!r}", "cutoff_fraction")
    csv_options = _parse_csv_options(_get_table(merged, "csv", key_at.get("csv", at)), key_at.get("csv", at))

    # Time column.
    time_table = _get_table(merged, "time", key_at.get("time", at))
    if time_table is None:
        raise at.error("required key missing: the raw time column, time = { column = \"...\", unit = \"s\" }", "time")
    tat = key_at["time"].sub("time")
    _check_keys(time_table, _TIME_KEYS, tat, elsewhere={
        "offset": "does not belong to time: shift time zero with zero = { offset_s = ... }",
        "sign": "does not belong to time: time runs forward"})
    time_column = _get_str(time_table, "column", tat, required=True)
    time_conversion = _parse_conversion(time_table, "time", tat, offset_and_sign=False)

    # Channels: the layout's, then the test's own.
    entries: list[Any] = []
    at_of: list[_At] = []
    for source_at, value in ((lay_at, layouts[layout_name].get("channels") if layout_name else None),
                             (at, table.get("channels"))):
        if value is None:
            continue
        assert source_at is not None
        if not isinstance(value, list):
            raise source_at.error(f"channels must be an array of tables, got {_type_name(value)}", "channels")
        for number, entry in enumerate(value, start=1):
            column = entry.get("column") if isinstance(entry, dict) else None
            label = f"channels #{number}" + (f" (column {column!r})" if isinstance(column, str) else "")
            entries.append(entry)
            at_of.append(source_at.sub(label))
    if not entries:
        raise at.error("no channels: map at least a stroke channel", "channels")
    channels = _parse_channels(entries, kind, at_of, files)
    names = {c.name for c in channels}
    if kind == "drop" and not any(c.quantity == "stroke" for c in channels):
        raise at.error("a drop test needs at least one stroke channel (the format requires a stroke_m_k column)",
                       "channels")
    if kind == "quasi_static":
        for need in ("stroke_m", "force_N"):
            if need not in names:
                raise at.error(f"a quasi_static test needs both a stroke and a force channel; {need} is not mapped",
                               "channels")

    zero = _parse_zero(_get_table(merged, "zero", key_at.get("zero", at)), kind, key_at.get("zero", at),
                       "accel_m_s2" in names, files)

    # Manifest keys.
    meta: dict[str, Any] = {}
    if kind == "drop":
        meta["condition"] = _get_int(table, "condition", at, required=True)
        meta["drop_height_m"] = _get_num(table, "drop_height_m", at, required=True, positive=True)
    else:
        damper = _get_int(table, "damper", at, required=True)
        if damper is not None and damper < 1:
            raise at.error(f"damper numbers start at 1, got {damper}", "damper")
        meta["damper"] = damper
        meta["speed_m_s"] = _get_num(table, "speed_m_s", at, required=True, positive=True)
    temperature = _get_num(table, "temperature_K", at, positive=True)
    notes = _get_str(table, "notes", at)
    repeat = _get_int(table, "repeat", at)
    for key, value in (("temperature_K", temperature), ("notes", notes), ("repeat", repeat)):
        if value is not None:
            meta[key] = value
    return _TestSpec(index=index, id=test_id, kind=kind, at=at, files=files, out_file=out_file,
                     rate_hz=rate_hz, duration_s=duration_s, time_column=time_column,  # type: ignore[arg-type]
                     time_conversion=time_conversion, zero=zero, channels=channels, interpolation=interpolation,
                     cutoff_fraction=DEFAULT_CUTOFF_FRACTION if cutoff is None else cutoff, csv=csv_options,
                     meta=meta, key_at=key_at)


def _parse_map(doc: dict[str, Any], file: str) -> _Map:
    """Check a parsed mapping file; raise :class:`ImportMapError` at the first fault."""
    top = _At(file)
    _check_keys(doc, _TOP_KEYS, top)
    fmt = doc.get("format")
    if fmt is None:
        raise top.error(f"required key missing; a mapping file says format = {MAP_FORMAT!r}", "format")
    if fmt != MAP_FORMAT:
        raise top.error(f"unknown format {fmt!r}; this tool reads {MAP_FORMAT!r}", "format")
    name = _get_str(doc, "name", top, required=True)
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise top.error(f"description must be a string, got {_type_name(description)}", "description")
    synthetic = doc.get("synthetic", False)
    if not isinstance(synthetic, bool):
        raise top.error(f"synthetic must be true or false, got {synthetic!r}", "synthetic")
    if synthetic and not description.startswith("SYNTHETIC"):
        raise top.error("a synthetic dataset's description must start with \"SYNTHETIC\" so no one mistakes it "
                        "for measurements", "description")
    layouts = _get_table(doc, "layouts", top) or {}
    for lname, ltable in layouts.items():
        lat = _At(file, f"[layouts.{lname}]")
        if not isinstance(ltable, dict):
            raise lat.error(f"a layout must be a table, got {_type_name(ltable)}")
        _check_keys(ltable, _SHARED_KEYS, lat, elsewhere={
            k: "belongs to each test, not to a layout" for k in (*_TEST_KEYS, *_KIND_KEYS["drop"], *_KIND_KEYS["quasi_static"])
            if k not in _SHARED_KEYS})
    tables = doc.get("tests")
    if tables is None or tables == []:
        raise top.error("no [[tests]] tables: the map lists no tests", "tests")
    if not isinstance(tables, list):
        raise top.error("tests must be an array of tables, written [[tests]]", "tests")
    tests: list[_TestSpec] = []
    ids: dict[str, int] = {}
    outs: dict[str, str] = {}
    for index, table in enumerate(tables, start=1):
        spec = _parse_test(index, table, layouts, top)
        if spec.id in ids:
            raise spec.at.error(f"duplicate id {spec.id!r} (also [[tests]] #{ids[spec.id]})", "id")
        ids[spec.id] = index
        key = spec.out_file.lower()  # output names that collide on a case-insensitive disk
        if key in outs or key in ("manifest.toml", "truth.toml", REPORT):
            other = f"test {outs[key]!r}" if key in outs else "the dataset"
            raise spec.at.error(f"output file {spec.out_file!r} is already used by {other}; set out_file",
                                "out_file" if "out_file" in table else "id")
        outs[key] = spec.id
        tests.append(spec)
    return _Map(file=file, name=name, description=description, synthetic=synthetic, tests=tuple(tests))  # type: ignore[arg-type]


# --------------------------------------------------------------------------
# raw files
# --------------------------------------------------------------------------


@dataclass
class _RawFile:
    """One raw CSV file: its header and its data rows as text cells."""

    rel: str
    label: str
    names: list[str]
    rows: list[list[str]]
    first_line: int  # line number (1 = first line of the file) of the first data row

    def index(self, name: str) -> int | None:
        """Position of column ``name`` (``None`` if absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            return None

    def duplicated(self, name: str) -> list[int]:
        """1-based header positions of ``name`` when it appears more than once, else ``[]``."""
        hits = [j + 1 for j, n in enumerate(self.names) if n == name]
        return hits if len(hits) > 1 else []

    def values(self, name: str) -> np.ndarray:
        """Column ``name`` as float64; RecordingError naming the line and column of the first
        cell that is empty, not a number, NaN or infinite."""
        j = self.names.index(name)
        cells = [row[j] for row in self.rows]
        try:
            arr = np.array(cells, dtype=np.float64)
        except (ValueError, TypeError, OverflowError):
            arr = None
        if arr is None or not np.isfinite(arr).all():
            for i, cell in enumerate(cells):
                why = cell_problem(cell)
                if why is None:
                    try:
                        x = float(cell)
                    except ValueError:
                        why = f"not a number: {cell.strip()!r}"
                    else:
                        why = None if math.isfinite(x) else "not a finite number"
                if why:
                    raise RecordingError(self.label, f"line {self.first_line + i}, column {name!r}", why)
            if arr is None:  # pragma: no cover - numpy refused a column whose every cell reads as a number
                raise RecordingError(self.label, f"column {name!r}", "could not read the column's numbers")
        return arr


def _read_raw(path: Path, rel: str, label: str, options: _CsvOptions, spec: _TestSpec) -> _RawFile:
    """Read the header and the data rows of one raw file (cells stay text until a column is used)."""
    if not path.is_file():
        folder = path.parent
        present = sorted(p.name for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []
        listed = ", ".join(present[:12]) + (" ..." if len(present) > 12 else "")
        where = "files" if len(spec.files) > 1 else "file"
        raise spec.at.error(f"raw file {rel!r} not found in {str(folder)!r}" +
                            (f" (files there: {listed})" if present else " (no such folder)"), where)
    text = decode_text(read_bytes(path, label, "file not found"), label)
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    while lines and not lines[-1].strip():
        lines.pop()
    h = options.skip_rows
    if len(lines) <= h:
        raise RecordingError(label, f"line {h + 1}", f"no header row (the file has {len(lines)} lines; "
                             f"csv.skip_rows = {h} lines are skipped before the header)")
    try:
        names = [n.strip() for n in next(csv.reader([lines[h]], delimiter=options.delimiter, strict=True))]
    except (csv.Error, StopIteration) as exc:
        raise RecordingError(label, f"line {h + 1}", f"header row is not valid CSV ({exc})") from None
    first = h + 1 + options.skip_after_header
    body = lines[first:]
    if not body:
        raise RecordingError(label, f"line {first + 1}", "no data rows after the header")
    rows: list[list[str]] = []
    try:
        for i, row in enumerate(csv.reader(body, delimiter=options.delimiter, strict=True)):
            if not row or (len(row) == 1 and not row[0].strip()):
                raise RecordingError(label, f"line {first + 1 + i}", "blank line between data rows")
            if len(row) != len(names):
                raise RecordingError(label, f"line {first + 1 + i}",
                                     f"{len(row)} cells, but the header (line {h + 1}) has {len(names)} columns")
            rows.append(row)
    except csv.Error as exc:
        raise RecordingError(label, f"line {first + 1 + len(rows)}", f"row is not valid CSV ({exc})") from None
    return _RawFile(rel=rel, label=label, names=names, rows=rows, first_line=first + 1)


def _locate_column(spec: _TestSpec, raws: Sequence[_RawFile], column: str, file: str | None, at: _At,
                   key: str, purpose: str) -> _RawFile:
    """The raw file of ``spec`` that holds ``column`` (in ``file`` when given); errors name the map."""
    candidates = [r for r in raws if file is None or r.rel == file]
    holders = [r for r in candidates if r.index(column) is not None]
    if not holders:
        listing = "; ".join(f"{r.rel}: {', '.join(map(repr, r.names))}" for r in candidates)
        near = _nearest(column, [n for r in candidates for n in r.names])
        raise at.error(f"{purpose} column {column!r} is not in {' or '.join(repr(r.rel) for r in candidates)}"
                       f"{near}; columns present: {listing}", key)
    if len(holders) > 1:
        raise at.error(f"{purpose} column {column!r} is in several files ({', '.join(repr(r.rel) for r in holders)}); "
                       "say which with file = \"...\"", key)
    raw = holders[0]
    dup = raw.duplicated(column)
    if dup:
        raise at.error(f"{purpose} column {column!r} appears {len(dup)} times in the header of {raw.rel!r} "
                       f"(columns {', '.join(map(str, dup))}): it is ambiguous", key)
    return raw


def _time_of(raw: _RawFile, spec: _TestSpec) -> np.ndarray:
    """The raw time column of ``raw`` in seconds, checked finite and strictly increasing."""
    if raw.index(spec.time_column) is None:
        tat = spec.key_at["time"].sub("time")
        near = _nearest(spec.time_column, raw.names)
        raise tat.error(f"time column {spec.time_column!r} is not in {raw.rel!r}{near}; columns present: "
                        f"{', '.join(map(repr, raw.names))}", "column")
    dup = raw.duplicated(spec.time_column)
    if dup:
        raise spec.key_at["time"].sub("time").error(
            f"time column {spec.time_column!r} appears {len(dup)} times in the header of {raw.rel!r}", "column")
    t = spec.time_conversion.apply(raw.values(spec.time_column))
    if t.shape[0] < 4:
        raise RecordingError(raw.label, f"line {raw.first_line}", f"only {t.shape[0]} data rows; at least 4 are "
                             "needed to resample")
    bad = np.flatnonzero(~(np.diff(t) > 0))
    if bad.size:
        i = int(bad[0])
        j = raw.index(spec.time_column)
        a, b = raw.rows[i][j].strip(), raw.rows[i + 1][j].strip()
        what = "repeats" if t[i + 1] == t[i] else "goes back"
        raise RecordingError(raw.label, f"line {raw.first_line + i + 1}, column {spec.time_column!r}",
                             f"time not strictly increasing: {b} follows {a} on line {raw.first_line + i} "
                             f"(time {what}); a time column must increase from row to row")
    return t


# --------------------------------------------------------------------------
# time zero
# --------------------------------------------------------------------------


def _first_crossing(x: np.ndarray, level: float, falling: bool) -> int | None:
    """Index ``i >= 1`` of the first sample at or past ``level`` (below for ``falling``) after
    one that was not, or ``None``; ``0`` when the first sample is already past it."""
    past = x <= level if falling else x >= level
    idx = np.flatnonzero(past)
    return None if idx.size == 0 else int(idx[0])


def _crossing_time(t: np.ndarray, x: np.ndarray, i: int, level: float) -> float:
    """Time where the straight line from sample ``i - 1`` to ``i`` reaches ``level``."""
    x0, x1 = float(x[i - 1]), float(x[i])
    frac = 0.0 if x1 == x0 else (level - x0) / (x1 - x0)
    return float(t[i - 1] + min(max(frac, 0.0), 1.0) * (t[i] - t[i - 1]))


def _trigger_zero(spec: _TestSpec, raws: Sequence[_RawFile], times: Mapping[str, np.ndarray]) -> tuple[float, str]:
    """Raw time (s) of the trigger column's first crossing of its threshold, and a sentence."""
    z = spec.zero
    assert z.column is not None
    raw = _locate_column(spec, raws, z.column, z.file, z.at, "trigger", "trigger")
    if z.column == spec.time_column:
        raise z.at.error("the trigger column is the time column", "trigger")
    x = raw.values(z.column)
    t = times[raw.rel]
    falling = z.edge == "falling"
    i = _first_crossing(x, z.threshold, falling)
    side = "at or below" if falling else "at or above"
    if i == 0:
        raise RecordingError(raw.label, f"line {raw.first_line}, column {z.column!r}",
                             f"the trigger is already {side} its threshold {z.threshold:g} at the first sample: "
                             f"no pre-trigger record to find its {z.edge} edge in (check threshold and edge in "
                             f"{spec.at.file})")
    if i is None:
        raise RecordingError(raw.label, f"column {z.column!r}",
                             f"the trigger never crosses its threshold {z.threshold:g} ({z.edge} edge; the column "
                             f"spans {float(x.min()):g} to {float(x.max()):g}); check threshold and edge in {spec.at.file}")
    t0 = _crossing_time(t, x, i, z.threshold)
    return t0, (f"trigger column '{z.column}' ({raw.rel}) {z.edge} through {z.threshold:g} between lines "
                f"{raw.first_line + i - 1} and {raw.first_line + i}, at raw t = {t0:.7g} s")


def _uniform(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """``(t_u, x_u, dt)``: ``x`` on a uniform grid at the median step (linear interpolation when
    the steps vary by more than 1 %; the samples themselves otherwise)."""
    dt_all = np.diff(t)
    dt = float(np.median(dt_all))
    if float(np.max(np.abs(dt_all / dt - 1.0))) <= RATE_TOLERANCE:
        return t, x, dt
    n = int(math.floor((t[-1] - t[0]) / dt)) + 1
    tu = t[0] + dt * np.arange(n)
    return tu, np.interp(tu, t, x), dt


def _release_zero(spec: _TestSpec, raws: Sequence[_RawFile], times: Mapping[str, np.ndarray]) -> tuple[float, str]:
    """Raw time (s) of the release: the first downward crossing of ``level_m_s2`` by the body
    acceleration (SI, the format's convention) smoothed by a centred moving mean of ``window_s``."""
    z = spec.zero
    ch = next(c for c in spec.channels if c.name == "accel_m_s2")
    raw = _locate_column(spec, raws, ch.column, ch.file, ch.at, "column", "source")
    t_u, a_u, dt = _uniform(times[raw.rel], ch.conversion.apply(raw.values(ch.column)))
    n_win = max(1, int(round(z.window_s / dt)))
    n_win += 1 - n_win % 2  # odd, so the mean is centred on a sample (zero phase)
    if n_win > a_u.shape[0]:
        raise z.at.error(f"window_s = {z.window_s:g} s is longer than the record of {ch.column!r}", "window_s")
    half = n_win // 2
    smooth = np.convolve(a_u, np.full(n_win, 1.0 / n_win), mode="valid")
    ts = t_u[half: half + smooth.shape[0]]
    i = _first_crossing(smooth, z.level_m_s2, falling=True)
    hint = ("the format's acceleration is kinematic and upward positive: 0 at rest, -9.81 m/s2 in free fall; "
            "check the accel channel's sign and offset")
    if i == 0:
        raise RecordingError(raw.label, f"column {ch.column!r}",
                             f"no release to detect: the body acceleration is already at or below {z.level_m_s2:.4g} "
                             f"m/s2 at the start of the record (no rest before the release); {hint}, or use a trigger "
                             f"or offset_s in {spec.at.file}")
    if i is None:
        raise RecordingError(raw.label, f"column {ch.column!r}",
                             f"no release found: the body acceleration ({n_win}-sample mean) never falls to "
                             f"{z.level_m_s2:.4g} m/s2 (it spans {float(smooth.min()):.4g} to {float(smooth.max()):.4g} "
                             f"m/s2); {hint}")
    t0 = _crossing_time(ts, smooth, i, z.level_m_s2)
    n20 = max(1, int(round(0.02 / dt)))
    rest = smooth[max(0, i - n_win - n20): max(1, i - n_win)]
    fall = smooth[i + n_win: i + n_win + n20]
    levels = f"; rest level {float(np.median(rest)):.3g} m/s2"
    if fall.size:
        levels += f", free-fall level {float(np.median(fall)):.3g} m/s2 (expected 0 and -9.81)"
    return t0, (f"release detected: body acceleration '{ch.column}' ({raw.rel}; centred {n_win}-sample "
                f"= {n_win * dt * 1e3:.3g} ms mean) falls through {z.level_m_s2:.4g} m/s2 at raw t = {t0:.7g} s{levels}")


def _time_zero(spec: _TestSpec, raws: Sequence[_RawFile], times: Mapping[str, np.ndarray]) -> tuple[float, str]:
    """Raw time (s) of t = 0 by the test's rule, and a sentence for the report."""
    z = spec.zero
    if z.rule == "trigger":
        return _trigger_zero(spec, raws, times)
    if z.rule == "detect":
        return _release_zero(spec, raws, times)
    if z.rule == "offset_s":
        return z.offset_s, f"given: offset_s = {z.offset_s:g} s (t = raw time − {z.offset_s:g} s)"
    t0 = max(float(t[0]) for t in times.values())
    return t0, f"the first sample (raw t = {t0:.7g} s): no zero rule, a quasi_static record starts its cycle"


# --------------------------------------------------------------------------
# resampling
# --------------------------------------------------------------------------


def _lowpass_taps(fs_hz: float, pass_hz: float, stop_hz: float) -> np.ndarray:
    """Odd-length Kaiser-window FIR low-pass at ``fs_hz``: gain 1 (within 0.1 %) up to
    ``pass_hz``, at least :data:`STOPBAND_DB` down from ``stop_hz`` on."""
    from scipy.signal import firwin, kaiserord

    numtaps, beta = kaiserord(STOPBAND_DB, (stop_hz - pass_hz) / (0.5 * fs_hz))
    numtaps += 1 - numtaps % 2  # odd: symmetric about its centre tap, so applied centred it has zero phase
    return firwin(numtaps, 0.5 * (pass_hz + stop_hz), window=("kaiser", beta), fs=fs_hz)


def _zero_phase(x: np.ndarray, taps: np.ndarray) -> np.ndarray:
    """``x`` (samples along axis 0) filtered by the symmetric ``taps`` centred on each sample;
    the ends are extended by odd reflection (as ``scipy.signal.filtfilt`` does) so that a
    level or a slope carries on through the edge."""
    from scipy.signal import oaconvolve

    h = taps.shape[0] // 2
    head = 2.0 * x[:1] - x[h:0:-1]
    tail = 2.0 * x[-1:] - x[-2:-h - 2:-1]
    padded = np.concatenate([head, x, tail], axis=0)
    return oaconvolve(padded, taps[:, None], mode="valid", axes=0)


class _TooShort(Exception):
    """A record with fewer samples than the anti-alias filter it needs has taps."""


def _on_grid(t: np.ndarray, rate_hz: float) -> int | None:
    """``j0`` when the samples ``t`` are exactly ``(j0 + i) / rate_hz`` (to 1e-6 of a step), else ``None``."""
    pos = t * rate_hz
    j = np.round(pos)
    if np.max(np.abs(pos - j)) > 1e-6 or np.any(np.diff(j) != 1):
        return None
    return int(j[0])


@dataclass
class _Resampler:
    """How one raw file of a test becomes samples on the output grid ``k / rate_hz``."""

    rel: str
    t_rel: np.ndarray  # raw time relative to time zero (s)
    rate_hz: float
    interpolation: str
    raw_rate_hz: float  # from the median step
    step_min_s: float
    step_max_s: float
    uniform: bool
    factor: int = 0  # m: the fine grid is m * rate_hz; 0 when no filter is needed
    taps: np.ndarray | None = None
    pass_hz: float = 0.0
    stop_hz: float = 0.0
    t_end_s: float = 0.0  # the last output time this file can give (no extrapolation, no filter edge)

    @classmethod
    def plan(cls, rel: str, t_rel: np.ndarray, rate_hz: float, interpolation: str, cutoff_fraction: float) -> _Resampler:
        """Choose the way for a raw time base ``t_rel`` (time zero already subtracted)."""
        steps = np.diff(t_rel)
        step = float(np.median(steps))
        r = cls(rel=rel, t_rel=t_rel, rate_hz=rate_hz, interpolation=interpolation, raw_rate_hz=1.0 / step,
                step_min_s=float(steps.min()), step_max_s=float(steps.max()),
                uniform=float(np.max(np.abs(steps / step - 1.0))) <= RATE_TOLERANCE)
        r.t_end_s = float(t_rel[-1])
        if r.raw_rate_hz > rate_hz * (1.0 + RATE_TOLERANCE):
            # Fine grid at an integer multiple of the output rate, at least (within 1 %) the raw rate.
            r.factor = max(2, math.ceil(r.raw_rate_hz / rate_hz * (1.0 - RATE_TOLERANCE)))
            r.stop_hz = 0.5 * rate_hz
            r.pass_hz = cutoff_fraction * r.stop_hz
            r.taps = _lowpass_taps(r.factor * rate_hz, r.pass_hz, r.stop_hz)
            r.t_end_s -= (r.taps.shape[0] // 2) / (r.factor * rate_hz)  # drop what the filter's edge reaches
        return r

    @property
    def filter_half_s(self) -> float:
        """Half the filter's length in seconds (0 without a filter)."""
        return 0.0 if self.taps is None else (self.taps.shape[0] // 2) / (self.factor * self.rate_hz)

    def _interpolate(self, values: np.ndarray, t_new: np.ndarray) -> np.ndarray:
        """``values`` (rows at ``t_rel``) at the times ``t_new`` (inside the raw span)."""
        if self.interpolation == "linear":
            return np.column_stack([np.interp(t_new, self.t_rel, values[:, j]) for j in range(values.shape[1])])
        from scipy.interpolate import CubicSpline

        return CubicSpline(self.t_rel, values, axis=0)(t_new)

    def apply(self, values: np.ndarray, n_out: int) -> np.ndarray:
        """``values`` (one column per channel, rows at the raw times) at ``t_k = k / rate_hz``,
        ``k = 0 .. n_out - 1`` (every ``t_k`` within :attr:`t_end_s`)."""
        if self.taps is None:
            j0 = _on_grid(self.t_rel, self.rate_hz)
            if j0 is not None and j0 <= 0:
                return values[-j0: -j0 + n_out]
            return self._interpolate(values, np.arange(n_out) / self.rate_hz)
        fine = self.factor * self.rate_hz
        j0 = _on_grid(self.t_rel, fine)
        if j0 is not None:
            fine_values = values
        else:
            j0 = math.ceil(self.t_rel[0] * fine - 1e-9)
            j1 = math.floor(self.t_rel[-1] * fine + 1e-9)
            fine_values = self._interpolate(values, np.arange(j0, j1 + 1) / fine)
        if fine_values.shape[0] <= self.taps.shape[0]:
            raise _TooShort  # the caller names the file
        filtered = _zero_phase(fine_values, self.taps)
        picks = np.arange(n_out) * self.factor - j0
        return filtered[picks]

    def describe(self) -> str:
        """What happens to this file's samples, in one sentence."""
        if self.uniform:
            base = f"uniform at {self.raw_rate_hz:.6g} Hz"
        else:
            base = (f"non-uniform (steps {_fmt_time(self.step_min_s)} to {_fmt_time(self.step_max_s)}, "
                    f"median {self.raw_rate_hz:.6g} Hz)")
        if self.taps is not None:
            fine = self.factor * self.rate_hz
            grid = "taken as it is" if _on_grid(self.t_rel, fine) is not None else f"{self.interpolation} interpolation"
            return (f"{base}; resampled to {self.rate_hz:g} Hz: {grid} onto a uniform {fine:g} Hz grid, "
                    f"zero-phase Kaiser-window FIR low-pass ({self.taps.shape[0]} taps; pass band to "
                    f"{self.pass_hz:g} Hz, ≥ {STOPBAND_DB:g} dB down from the new Nyquist frequency "
                    f"{self.stop_hz:g} Hz), then one sample in {self.factor} kept")
        if _on_grid(self.t_rel, self.rate_hz) is not None:
            return f"{base}; its samples lie on the output grid: copied, not resampled"
        if self.raw_rate_hz < self.rate_hz * (1.0 - RATE_TOLERANCE):
            return (f"{base}; UPSAMPLED to {self.rate_hz:g} Hz by {self.interpolation} interpolation: the record "
                    f"holds nothing above {0.5 * self.raw_rate_hz:.6g} Hz")
        return f"{base}; {self.interpolation} interpolation onto the uniform {self.rate_hz:g} Hz grid (no filter needed)"


# --------------------------------------------------------------------------
# one test
# --------------------------------------------------------------------------


def _fmt_time(x_s: float) -> str:
    """A time (or time step) in µs, ms or s for the report."""
    if abs(x_s) < 1e-3:
        return f"{x_s * 1e6:.4g} µs"
    return f"{x_s * 1e3:.4g} ms" if abs(x_s) < 1.0 else f"{x_s:.6g} s"


def _import_test(spec: _TestSpec, raw_dir: Path) -> tuple[QuasiStaticTest | DropTest, list[str]]:
    """Read, convert, shift and resample one test; return its record and its report lines."""
    raws = [_read_raw(raw_dir / rel, rel, str(raw_dir / rel), spec.csv, spec) for rel in spec.files]
    times = {r.rel: _time_of(r, spec) for r in raws}

    # Every channel's source, each column used once.
    sources: dict[str, _RawFile] = {}
    used: dict[tuple[str, str], _Channel] = {}
    for ch in spec.channels:
        raw = _locate_column(spec, raws, ch.column, ch.file, ch.at, "column", "source")
        if ch.column == spec.time_column:
            raise ch.at.error(f"column {ch.column!r} is the time column; it cannot be a channel too", "column")
        key = (raw.rel, ch.column)
        if key in used:
            raise ch.at.error(f"column {ch.column!r} of {raw.rel!r} is mapped twice: to {used[key].name} "
                              f"({used[key].at.scope}) and to {ch.name}; map each column once", "column")
        used[key] = ch
        sources[ch.name] = raw

    t0, zero_text = _time_zero(spec, raws, times)
    zero_key = spec.zero.at
    plans: dict[str, _Resampler] = {}
    trigger_file = None
    if spec.zero.rule == "trigger":
        trigger_file = _locate_column(spec, raws, spec.zero.column, spec.zero.file, spec.zero.at, "trigger", "trigger").rel
    for raw in raws:
        if not any(sources[c.name] is raw for c in spec.channels):
            if raw.rel != trigger_file:  # listed but used by nothing: a slip in the map, not something to skip
                raise spec.at.error(f"raw file {raw.rel!r} is listed, but no channel and no trigger uses it", "files")
            continue  # a file that holds only the trigger adds no channel
        t_rel = times[raw.rel] - t0
        if t_rel[0] > 1e-9 / spec.rate_hz:
            raise zero_key.error(f"time zero (raw t = {t0:.7g} s) comes before the first sample of {raw.rel!r} "
                                 f"(raw t = {float(times[raw.rel][0]):.7g} s): the record must cover t = 0",
                                 None if spec.zero.rule == "first" else spec.zero.rule)
        plans[raw.rel] = _Resampler.plan(raw.rel, t_rel, spec.rate_hz, spec.interpolation, spec.cutoff_fraction)

    t_end = min(p.t_end_s for p in plans.values())
    if spec.duration_s is not None:
        t_end = min(t_end, spec.duration_s)
    n_out = int(math.floor(t_end * spec.rate_hz + 1e-9)) + 1 if t_end >= 0 else 0
    if n_out < 2:
        half = max(p.filter_half_s for p in plans.values())
        why = f"; the anti-alias filter drops the last {_fmt_time(half)} of a record" if half else ""
        raise spec.at.error(f"the records hold less than two output samples after time zero (they end "
                            f"{_fmt_time(min(float(p.t_rel[-1]) for p in plans.values()))} after it{why})", "rate_hz")

    out: dict[str, np.ndarray] = {}
    for rel, plan in plans.items():
        chans = [c for c in spec.channels if sources[c.name].rel == rel]
        raw = sources[chans[0].name]
        values = np.column_stack([c.conversion.apply(raw.values(c.column)) for c in chans])
        try:
            resampled = plan.apply(values, n_out)
        except _TooShort:
            raise RecordingError(raw.label, "", f"only {values.shape[0]} rows: too short for the anti-alias "
                                 f"filter ({plan.taps.shape[0]} taps) that resampling to {spec.rate_hz:g} Hz "
                                 "needs") from None
        for j, c in enumerate(chans):
            out[c.name] = np.ascontiguousarray(resampled[:, j])
    time_s = np.arange(n_out) / spec.rate_hz

    # The format's physical limits, checked here so the message names the map and the column.
    for c in spec.channels:
        y = out[c.name]
        if c.quantity == "stroke" and float(y.min()) < MIN_STROKE_M:
            i = int(np.argmin(y))
            raise c.at.error(f"{c.name} from column {c.column!r} reaches {y[i] * 1e3:.4g} mm at t = {time_s[i]:.6g} s, "
                             "more than 1 mm beyond full extension (stroke is 0 at full extension, positive in "
                             "compression): check offset and sign", "offset")
        if c.dimension == "force" and float(np.abs(y).max()) > MAX_ABS_FORCE_N:
            i = int(np.argmax(np.abs(y)))
            raise c.at.error(f"{c.name} from column {c.column!r} reaches {y[i]:.4g} N at t = {time_s[i]:.6g} s, beyond "
                             "1 MN: check unit and scale", "scale" if c.conversion.unit is None else "unit")

    extra = {"imported_from": list(spec.files), "time_zero_raw_s": t0}
    common = dict(id=spec.id, file=spec.out_file, sample_rate_hz=spec.rate_hz, time_s=time_s, extra=extra,
                  temperature_K=spec.meta.get("temperature_K"), notes=spec.meta.get("notes"),
                  repeat=spec.meta.get("repeat"))
    if spec.kind == "quasi_static":
        record: QuasiStaticTest | DropTest = QuasiStaticTest(
            damper=spec.meta["damper"], speed_m_s=spec.meta["speed_m_s"], stroke_m=out["stroke_m"],
            force_N=out["force_N"], **common)
    else:
        legs = sorted({c.leg for c in spec.channels if c.leg is not None})
        record = DropTest(
            condition=spec.meta["condition"], drop_height_m=spec.meta["drop_height_m"], dampers=tuple(legs),
            stroke_m={c.leg: out[c.name] for c in spec.channels if c.quantity == "stroke"},
            main_force_N={c.leg: out[c.name] for c in spec.channels if c.quantity == "main_force"},
            aux_force_N={c.leg: out[c.name] for c in spec.channels if c.quantity == "aux_force"},
            accel_m_s2=out.get("accel_m_s2"), **common)
    return record, _report_test(spec, record, raws, times, plans, sources, t0, zero_text, n_out)


def _report_test(spec: _TestSpec, record: QuasiStaticTest | DropTest, raws: Sequence[_RawFile],
                 times: Mapping[str, np.ndarray], plans: Mapping[str, _Resampler], sources: Mapping[str, _RawFile],
                 t0: float, zero_text: str, n_out: int) -> list[str]:
    """The import report's section on one test (Markdown lines)."""
    if isinstance(record, DropTest):
        what = (f"drop, condition {record.condition}, drop height {record.drop_height_m:g} m, "
                f"legs {', '.join(map(str, record.dampers))}")
    else:
        what = f"quasi_static, damper {record.damper}, speed {record.speed_m_s:g} m/s"
    lines = [f"## {spec.id} ({what}) → `{spec.out_file}`", ""]
    t_end_out = (n_out - 1) / spec.rate_hz
    lines.append(f"- time zero: {zero_text}")
    for raw in raws:
        t = times[raw.rel]
        lines.append(f"- raw file `{raw.rel}`: {len(raw.rows)} rows, {len(raw.names)} columns; time "
                     f"`{spec.time_column}` × {spec.time_conversion.factor:g} s, raw t = {float(t[0]):.7g} to "
                     f"{float(t[-1]):.7g} s")
        plan = plans.get(raw.rel)
        if plan is None:
            lines.append("  - holds no mapped channel (used for time zero only)")
            continue
        lines.append(f"  - {plan.describe()}")
        before, after = -float(plan.t_rel[0]), float(plan.t_rel[-1]) - t_end_out
        if before > 0:
            lines.append(f"  - dropped: {_fmt_time(before)} before t = 0")
        if plan.taps is not None and before < plan.filter_half_s:
            lines.append(f"  - NOTE: only {_fmt_time(max(before, 0.0))} of record before t = 0, less than the filter's "
                         f"half length {_fmt_time(plan.filter_half_s)}: the first samples are filtered against a "
                         "mirrored start")
        if after > 0.5 / spec.rate_hz:
            # Name the limit that set the end of the output: duration_s, this file's filter edge, another file.
            ends = {rel: p.t_end_s for rel, p in plans.items()}
            if spec.duration_s is not None and spec.duration_s <= min(ends.values()):
                reason = f"duration_s = {spec.duration_s:g} s"
            elif ends[raw.rel] == min(ends.values()) and plan.taps is not None:
                reason = f"the anti-alias filter's half length {_fmt_time(plan.filter_half_s)} at the record's end"
            elif ends[raw.rel] == min(ends.values()):
                reason = "the last whole output step"
            else:
                reason = "another file of the test ends earlier"
            lines.append(f"  - dropped: {_fmt_time(after)} after the last output sample ({reason})")
        unmapped = [n for n in raw.names if n != spec.time_column and n != spec.zero.column
                    and not any(c.column == n and sources[c.name] is raw for c in spec.channels)]
        if unmapped:
            lines.append(f"  - not mapped (ignored): {', '.join(f'`{n}`' for n in unmapped)}")
    if spec.duration_s is not None and t_end_out < spec.duration_s - 0.5 / spec.rate_hz:
        lines.append(f"- NOTE: duration_s = {spec.duration_s:g} s asked, but the records give only "
                     f"{t_end_out:.6g} s after time zero")
    lines.append(f"- output: {n_out} samples at {spec.rate_hz:g} Hz, t = 0 to {t_end_out:.6g} s")
    lines += ["", "| channel | source column | file | conversion to SI |", "| --- | --- | --- | --- |"]
    for c in spec.channels:
        si = _SI_UNIT[c.dimension]
        lines.append(f"| {c.name} | `{c.column}` | `{sources[c.name].rel}` | {c.conversion.describe(si)} → {si} |")
    missing = record.missing_channels()
    lines += ["", f"- missing channels (absent from the dataset): {', '.join(missing) if missing else 'none'}", ""]
    return lines


# --------------------------------------------------------------------------
# the whole import
# --------------------------------------------------------------------------


def import_raw(raw_dir: str | os.PathLike[str], out_dir: str | os.PathLike[str],
               map_path: str | os.PathLike[str] | None = None, *, overwrite: bool = False) -> ImportResult:
    """Import the rig exports in ``raw_dir`` as the dataset folder ``out_dir``, as the map says.

    ``map_path`` is the mapping file (TOML, ``format = "lsd-import-map/1"``; default
    ``raw_dir/map.toml``); its raw file names are relative to ``raw_dir``.  In order: the
    map is read and checked whole; ``out_dir`` is checked (:func:`lsdjax.data.check_target`:
    it may be missing or empty, or -- with ``overwrite`` -- an earlier dataset holding
    nothing but its files and ``import_report.md``; a map with ``synthetic = true`` never
    replaces measured data); every test is read, converted to SI, shifted to its time zero
    and resampled to its ``rate_hz``; the records are checked against the format; and only
    then the dataset is written by :func:`lsdjax.data.write_dataset` (atomically), with
    ``import_report.md`` inside it.

    Returns an :class:`ImportResult` (folder, report text, records).  Raises
    :class:`ImportMapError` for a broken, ambiguous or unfitting map (naming the map file,
    the test or layout, the key), :class:`~lsdjax.data.RecordingError` for a broken raw file
    (naming the file, line and column), and the writer's ``DatasetExistsError`` /
    ``DatasetWriteError`` (:class:`lsdjax.LsdjaxError` subclasses) for an output folder it may
    not use.  On any failure nothing is written.
    """
    raw_path = Path(raw_dir)
    if not raw_path.is_dir():
        what = "is not a folder" if raw_path.exists() else "no such folder"
        raise RecordingError(str(raw_path), "", f"cannot read the raw exports: {what}")
    map_file = Path(map_path) if map_path is not None else raw_path / "map.toml"
    label = str(map_file)
    raw = read_bytes(map_file, label, "no such mapping file" + ("" if map_path is not None else
                                                                 f" (give --map; the default is {label})"))
    spec = _parse_map(parse_toml(raw, label), label)
    check_target(out_dir, overwrite=overwrite, synthetic=spec.synthetic, keep=(REPORT,))

    records: list[QuasiStaticTest | DropTest] = []
    sections: list[str] = []
    for test in spec.tests:
        record, lines = _import_test(test, raw_path)
        records.append(record)
        sections += lines
    head = [f"# Import report: {spec.name}", "",
            f"Imported by `python -m lsdjax.data import` from `{raw_path}` with the map `{map_file.name}` "
            f"({MAP_FORMAT}); {len(records)} test{'s' if len(records) != 1 else ''}"
            f" ({', '.join(r.id for r in records)}).",
            "Every channel is `sign × factor × (raw − offset)` in SI; t = 0 is each test's time zero; "
            "the anti-alias filters are zero-phase (no time shift).", ""]
    if spec.synthetic:
        head += ["SYNTHETIC: the map says these raw files were made by a simulator, not measured.", ""]
    report = "\n".join(head + sections).rstrip() + "\n"
    path = write_dataset(out_dir, spec.name, spec.description, records, synthetic=spec.synthetic,
                         overwrite=overwrite, attachments={REPORT: report.encode("utf-8")},
                         extra_manifest={"generator": "lsdjax.data import", "import_map": map_file.name})
    return ImportResult(path=path, report=report, tests=tuple(records))
