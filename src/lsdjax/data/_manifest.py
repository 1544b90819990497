"""Reading and checking ``manifest.toml`` (exchange format version 1).

Top level: ``format`` (required, exactly ``"lsd-recordings/1"``), ``name``
and ``description`` (strings; when absent, the folder name and ``""``),
``synthetic`` (our own optional key, a bool, default false) and the
``[[tests]]`` array of tables (at least one).  Other top-level keys are kept.

Each ``[[tests]]`` table needs, by ``kind``:

* ``quasi_static``: ``id, kind, damper, file, speed_m_s, sample_rate_hz``
* ``drop``: ``id, kind, condition, drop_height_m, file, sample_rate_hz, dampers``

and may have ``temperature_K`` (positive number), ``notes`` (string) and
``repeat`` (integer).  Types are strict: integers are TOML integers (not
floats, not booleans); numbers are TOML integers or floats and must be
finite.  ``id`` is a non-empty string, unique in the dataset; ``file`` a
relative path inside the dataset folder; ``damper`` and every entry of
``dampers`` an integer >= 1 (``dampers`` non-empty, no repeats);
``speed_m_s``, ``sample_rate_hz`` and ``drop_height_m`` positive.  Unknown
keys are kept.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import PurePosixPath, PureWindowsPath
from typing import Any

from ._csv import decode_text
from ._errors import RecordingError
from ._records import FORMAT

__all__ = [
    "MANIFEST",
    "KINDS",
    "REQUIRED_KEYS",
    "OPTIONAL_KEYS",
    "TOP_LEVEL_KEYS",
    "TestEntry",
    "Manifest",
    "parse_toml",
    "validate_manifest",
]

MANIFEST = "manifest.toml"
KINDS = ("quasi_static", "drop")
REQUIRED_KEYS: dict[str, tuple[str, ...]] = {
    "quasi_static": ("id", "kind", "damper", "file", "speed_m_s", "sample_rate_hz"),
    "drop": ("id", "kind", "condition", "drop_height_m", "file", "sample_rate_hz", "dampers"),
}
OPTIONAL_KEYS = ("temperature_K", "notes", "repeat")
TOP_LEVEL_KEYS = ("format", "name", "description", "synthetic", "tests")
_POSITIVE = {"speed_m_s", "sample_rate_hz", "drop_height_m", "temperature_K"}
_INT_KEYS = {"damper", "condition", "repeat"}
_FLOAT_KEYS = {"speed_m_s", "sample_rate_hz", "drop_height_m", "temperature_K"}
_STR_KEYS = {"id", "kind", "file", "notes"}
_TOML_POS = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")
_TOML_EOF = re.compile(r"\s*\(at end of document\)\s*$")


@dataclass
class TestEntry:
    """One checked ``[[tests]]`` table: known keys (typed) and unknown ones."""

    index: int  # 1-based position in the manifest
    kind: str
    keys: dict[str, Any]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def where(self) -> str:
        return f"[[tests]] #{self.index}"


@dataclass
class Manifest:
    """A checked manifest."""

    format: str
    name: str
    description: str
    synthetic: bool
    extra: dict[str, Any]
    tests: list[TestEntry]


def parse_toml(raw: bytes, file: str) -> dict[str, Any]:
    """Decode UTF-8 and parse TOML, or raise RecordingError (with line and
    column when the TOML parser gives them)."""
    text = decode_text(raw, file)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        where = ""
        m = _TOML_POS.search(msg)
        if m:
            where = f"line {m.group(1)}, column {m.group(2)}"
            msg = msg[: m.start()]
        elif _TOML_EOF.search(msg):
            where = "end of file"
            msg = _TOML_EOF.sub("", msg)
        raise RecordingError(file, where, f"invalid TOML: {msg}") from None
    except (ValueError, RecursionError) as exc:  # defensive: tomllib internals
        raise RecordingError(file, "", f"invalid TOML: {exc}") from None


def _type_name(v: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a float", str: "a string",
            list: "an array", dict: "a table"}.get(type(v), type(v).__name__)


def _check_value(key: str, value: Any, file: str, where: str, label: str) -> Any:
    """Type-check one known key of a test table; returns the normalized value."""
    w = f"{where} key {key!r}"
    if key in _STR_KEYS:
        if not isinstance(value, str):
            raise RecordingError(file, w, f"{label}{key} must be a string, got {_type_name(value)} {value!r}")
        if key in ("id", "file") and not value.strip():
            raise RecordingError(file, w, f"{label}{key} must not be empty")
        return value
    if key in _INT_KEYS:
        if isinstance(value, bool) or not isinstance(value, int):
            raise RecordingError(
                file, w, f"{label}{key} must be an integer, got {_type_name(value)} {value!r}"
            )
        if key == "damper" and value < 1:
            raise RecordingError(file, w, f"{label}damper numbers start at 1, got {value}")
        return value
    if key in _FLOAT_KEYS:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise RecordingError(file, w, f"{label}{key} must be a number, got {_type_name(value)} {value!r}")
        x = float(value)
        if not math.isfinite(x):
            raise RecordingError(file, w, f"{label}{key} must be finite, got {value!r}")
        if key in _POSITIVE and not x > 0:
            raise RecordingError(file, w, f"{label}{key} must be positive, got {value!r}")
        return x
    if key == "dampers":
        if not isinstance(value, list):
            raise RecordingError(
                file, w, f"{label}dampers must be an array of damper numbers, got {_type_name(value)} {value!r}"
            )
        if not value:
            raise RecordingError(file, w, f"{label}dampers must list at least one damper")
        out: list[int] = []
        for k in value:
            if isinstance(k, bool) or not isinstance(k, int):
                raise RecordingError(file, w, f"{label}dampers must hold integers, got {k!r}")
            if k < 1:
                raise RecordingError(file, w, f"{label}damper numbers start at 1, got {k}")
            if k in out:
                raise RecordingError(file, w, f"{label}damper {k} is listed twice")
            out.append(k)
        return tuple(out)
    raise AssertionError(key)  # pragma: no cover


def _check_file_name(name: str, file: str, where: str, label: str) -> None:
    p = PurePosixPath(name)
    if (
        p.is_absolute()
        or PureWindowsPath(name).is_absolute()
        or ".." in p.parts
        or name in (MANIFEST, "truth.toml")
    ):
        raise RecordingError(
            file,
            f"{where} key 'file'",
            f"{label}file {name!r} must name a data file inside the dataset folder",
        )


def _check_test(index: int, table: Any, file: str) -> TestEntry:
    where = f"[[tests]] #{index}"
    if not isinstance(table, dict):
        raise RecordingError(file, where, f"each tests entry must be a table, got {_type_name(table)}")
    if "id" not in table:
        raise RecordingError(file, f"{where} key 'id'", "required key missing")
    test_id = _check_value("id", table["id"], file, where, "")
    label = f"test {test_id!r}: "
    if "kind" not in table:
        raise RecordingError(
            file, f"{where} key 'kind'", f"{label}required key missing (one of {', '.join(map(repr, KINDS))})"
        )
    kind = _check_value("kind", table["kind"], file, where, label)
    if kind not in KINDS:
        raise RecordingError(
            file, f"{where} key 'kind'", f"{label}unknown kind {kind!r}; known kinds are {', '.join(map(repr, KINDS))}"
        )
    keys: dict[str, Any] = {}
    required = REQUIRED_KEYS[kind]
    for key in required:
        if key not in table:
            raise RecordingError(
                file,
                f"{where} key {key!r}",
                f"{label}required key missing for a {kind} test (required: {', '.join(required)})",
            )
        keys[key] = _check_value(key, table[key], file, where, label)
    for key in OPTIONAL_KEYS:
        if key in table:
            keys[key] = _check_value(key, table[key], file, where, label)
    _check_file_name(keys["file"], file, where, label)
    extra = {k: v for k, v in table.items() if k not in keys}
    return TestEntry(index=index, kind=kind, keys=keys, extra=extra)


def validate_manifest(doc: dict[str, Any], default_name: str, file: str = MANIFEST) -> Manifest:
    """Check a parsed manifest; raise RecordingError at the first fault."""
    if "format" not in doc:
        raise RecordingError(file, "key 'format'", f"required key missing; the manifest must say format = {FORMAT!r}")
    fmt = doc["format"]
    if fmt != FORMAT:
        raise RecordingError(file, "key 'format'", f"unknown format {fmt!r}; this tool reads {FORMAT!r}")
    name = doc.get("name", default_name)
    if not isinstance(name, str):
        raise RecordingError(file, "key 'name'", f"name must be a string, got {_type_name(name)} {name!r}")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise RecordingError(
            file, "key 'description'", f"description must be a string, got {_type_name(description)}"
        )
    synthetic = doc.get("synthetic", False)
    if not isinstance(synthetic, bool):
        raise RecordingError(file, "key 'synthetic'", f"synthetic must be true or false, got {synthetic!r}")
    if "tests" not in doc:
        raise RecordingError(file, "[[tests]]", "no [[tests]] tables: the manifest lists no tests")
    tables = doc["tests"]
    if not isinstance(tables, list):
        raise RecordingError(file, "key 'tests'", "tests must be an array of tables, written [[tests]]")
    if not tables:
        raise RecordingError(file, "[[tests]]", "no [[tests]] tables: the manifest lists no tests")
    tests: list[TestEntry] = []
    seen: dict[str, int] = {}
    for index, table in enumerate(tables, start=1):
        entry = _check_test(index, table, file)
        tid = entry.keys["id"]
        if tid in seen:
            raise RecordingError(
                file, f"[[tests]] #{index} key 'id'", f"duplicate id {tid!r} (also [[tests]] #{seen[tid]})"
            )
        seen[tid] = index
        tests.append(entry)
    extra = {k: v for k, v in doc.items() if k not in TOP_LEVEL_KEYS}
    return Manifest(
        format=fmt, name=name, description=description, synthetic=synthetic, extra=extra, tests=tests
    )
