"""Typed, immutable records of one dataset: tests and the dataset itself.

The records are what :func:`lsdjax.data.load_dataset` hands upward and what
:func:`lsdjax.data.write_dataset` takes.  They hold numpy ``float64`` arrays
that are private copies marked read-only (``arr.flags.writeable is False``)
and read-only mappings (:class:`types.MappingProxyType`), so a record cannot
be changed after it is made.

Construction only checks structure (one-dimensional arrays of one length,
integer damper numbers, ...), raising :class:`TypeError`/:class:`ValueError`.
Whether the *content* obeys the exchange format (finite values, strictly
increasing time, sample rate, physical limits, positive speeds, ...) is
checked by the reader on every file and by the writer before anything is
written; both raise :class:`~lsdjax.data.RecordingError`.

Records compare equal when every field holds the same values (arrays by
value, ``-0.0 == 0.0`` as in numpy); :attr:`Dataset.path` is not compared.
Records are not hashable.
"""

from __future__ import annotations

import dataclasses
import operator
import re
import types
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

__all__ = ["FORMAT", "QuasiStaticTest", "DropTest", "Dataset", "Test"]

#: The only ``format`` this reader accepts (exchange format version 1).
FORMAT = "lsd-recordings/1"

_EMPTY: Mapping[Any, Any] = types.MappingProxyType({})


# --------------------------------------------------------------------------
# helpers: freezing values
# --------------------------------------------------------------------------


def _frozen_array(value: Any, what: str) -> np.ndarray:
    """A private read-only float64 1-D copy of ``value``."""
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{what}: cannot be made a float64 array ({exc})") from None
    if arr.ndim != 1:
        raise ValueError(f"{what}: must be one-dimensional, got shape {arr.shape}")
    arr.setflags(write=False)
    return arr


def _freeze(value: Any) -> Any:
    """Deep, read-only copy of a TOML-like value (dict -> mapping proxy, list -> tuple)."""
    if isinstance(value, Mapping):
        return types.MappingProxyType({str(k): _freeze(v) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, np.ndarray):
        return tuple(_freeze(v) for v in value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def thaw(value: Any) -> Any:
    """Inverse of :func:`_freeze`: plain dicts and lists (for TOML writing)."""
    if isinstance(value, Mapping):
        return {k: thaw(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [thaw(v) for v in value]
    return value


def _int(value: Any, what: str) -> int:
    if isinstance(value, bool):
        raise TypeError(f"{what}: must be an integer, got a bool")
    try:
        return operator.index(value)
    except TypeError:
        raise TypeError(f"{what}: must be an integer, got {value!r}") from None


def _float(value: Any, what: str) -> float:
    if isinstance(value, bool):
        raise TypeError(f"{what}: must be a number, got a bool")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{what}: must be a number, got {value!r}") from None


def _opt_float(value: Any, what: str) -> float | None:
    return None if value is None else _float(value, what)


def _opt_int(value: Any, what: str) -> int | None:
    return None if value is None else _int(value, what)


def _opt_str(value: Any, what: str) -> str | None:
    if value is not None and not isinstance(value, str):
        raise TypeError(f"{what}: must be a string, got {value!r}")
    return value


def _array_map(value: Any, what: str, key_int: bool) -> Mapping[Any, np.ndarray]:
    if value is None:
        return _EMPTY
    if not isinstance(value, Mapping):
        raise TypeError(f"{what}: must be a mapping, got {type(value).__name__}")
    out: dict[Any, np.ndarray] = {}
    for k, v in value.items():
        key = _int(k, f"{what} key") if key_int else k
        if not key_int and not isinstance(key, str):
            raise TypeError(f"{what}: column names must be strings, got {k!r}")
        out[key] = _frozen_array(v, f"{what}[{key!r}]")
    if key_int:
        out = dict(sorted(out.items()))
    return types.MappingProxyType(out)


_DROP_CHANNEL = re.compile(r"(stroke_m|main_force_N|aux_force_N)_\d+|time_s|accel_m_s2")


def _check_extra_names(test_id: str, names: Sequence[str], reserved: Any) -> None:
    for n in names:
        if reserved(n):
            raise ValueError(
                f"test {test_id!r}: extra column {n!r} has the name of a channel of the format; "
                "pass it as that channel or rename it"
            )


def default_file_name(test_id: str) -> str:
    """File name the writer uses for a test whose ``file`` was not given."""
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", test_id).strip("._") or "test"
    return f"{stem}.csv"


def _values_equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.shape == b.shape
            and bool(np.array_equal(a, b))
        )
    if isinstance(a, Mapping) or isinstance(b, Mapping):
        return (
            isinstance(a, Mapping)
            and isinstance(b, Mapping)
            and a.keys() == b.keys()
            and all(_values_equal(a[k], b[k]) for k in a)
        )
    if isinstance(a, (tuple, list)) or isinstance(b, (tuple, list)):
        return (
            isinstance(a, (tuple, list))
            and isinstance(b, (tuple, list))
            and len(a) == len(b)
            and all(_values_equal(x, y) for x, y in zip(a, b))
        )
    return bool(a == b)


class _RecordMixin:
    """Value equality over dataclass fields (arrays by value)."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(
            _values_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)  # type: ignore[arg-type]
            if f.compare
        )

    __hash__ = None  # type: ignore[assignment]


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


def _check_lengths(test_id: str, arrays: Mapping[str, np.ndarray]) -> int:
    lengths = {name: a.shape[0] for name, a in arrays.items()}
    n = lengths.get("time_s", 0)
    bad = {k: v for k, v in lengths.items() if v != n}
    if bad:
        raise ValueError(
            f"test {test_id!r}: every channel must have as many samples as time_s ({n}); "
            + ", ".join(f"{k} has {v}" for k, v in bad.items())
        )
    return n


# --------------------------------------------------------------------------
# quasi-static test
# --------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, eq=False, repr=False)
class QuasiStaticTest(_RecordMixin):
    """One constant-speed compression/extension run of one damper.

    Fields follow the ``[[tests]]`` keys and CSV columns of the exchange
    format; all quantities SI.  ``force_N`` is tension positive, ``stroke_m``
    compression positive (0 at full extension).

    ``file`` is the CSV name inside the dataset folder; when not given it is
    derived from ``id`` (see :func:`default_file_name`).  ``extra`` holds the
    unknown keys of the test's ``[[tests]]`` table, ``extra_columns`` the CSV
    columns beyond ``time_s, stroke_m, force_N`` (in file order); both are kept
    verbatim and otherwise ignored.
    """

    kind: ClassVar[str] = "quasi_static"

    id: str
    damper: int
    speed_m_s: float
    sample_rate_hz: float
    time_s: np.ndarray
    stroke_m: np.ndarray
    force_N: np.ndarray
    file: str | None = None
    temperature_K: float | None = None
    notes: str | None = None
    repeat: int | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)
    extra_columns: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.id, str):
            raise TypeError(f"id: must be a string, got {self.id!r}")
        _set(self, "damper", _int(self.damper, "damper"))
        _set(self, "speed_m_s", _float(self.speed_m_s, "speed_m_s"))
        _set(self, "sample_rate_hz", _float(self.sample_rate_hz, "sample_rate_hz"))
        for name in ("time_s", "stroke_m", "force_N"):
            _set(self, name, _frozen_array(getattr(self, name), name))
        _set(self, "file", _opt_str(self.file, "file") or default_file_name(self.id))
        _set(self, "temperature_K", _opt_float(self.temperature_K, "temperature_K"))
        _set(self, "notes", _opt_str(self.notes, "notes"))
        _set(self, "repeat", _opt_int(self.repeat, "repeat"))
        _set(self, "extra", _freeze(self.extra or {}))
        _set(self, "extra_columns", _array_map(self.extra_columns, "extra_columns", False))
        _check_extra_names(self.id, list(self.extra_columns), lambda n: n in ("time_s", "stroke_m", "force_N"))
        _check_lengths(self.id, self.columns())

    @classmethod
    def new(
        cls,
        id: str,
        damper: int,
        time_s: Any,
        stroke_m: Any,
        force_N: Any,
        *,
        speed_m_s: float,
        sample_rate_hz: float,
        **optional: Any,
    ) -> QuasiStaticTest:
        """Build a test from arrays (no file needed); ``optional`` takes the
        remaining keyword fields (``file``, ``temperature_K``, ``notes``,
        ``repeat``, ``extra``, ``extra_columns``)."""
        return cls(
            id=id,
            damper=damper,
            time_s=time_s,
            stroke_m=stroke_m,
            force_N=force_N,
            speed_m_s=speed_m_s,
            sample_rate_hz=sample_rate_hz,
            **optional,
        )

    # -- views -------------------------------------------------------------

    @property
    def n_samples(self) -> int:
        """Number of samples (data rows)."""
        return int(self.time_s.shape[0])

    @property
    def duration_s(self) -> float:
        """``time_s[-1] - time_s[0]`` (0.0 for fewer than two samples)."""
        return float(self.time_s[-1] - self.time_s[0]) if self.n_samples > 1 else 0.0

    @property
    def dampers(self) -> tuple[int, ...]:
        """``(damper,)``, for symmetry with :attr:`DropTest.dampers`."""
        return (self.damper,)

    def columns(self) -> dict[str, np.ndarray]:
        """Every CSV column, name -> array, in the order the writer uses."""
        cols = {"time_s": self.time_s, "stroke_m": self.stroke_m, "force_N": self.force_N}
        cols.update(self.extra_columns)
        return cols

    def missing_channels(self) -> tuple[str, ...]:
        """Always ``()``: a quasi-static file has all its channels or is invalid."""
        return ()

    def __repr__(self) -> str:
        return (
            f"QuasiStaticTest(id={self.id!r}, damper={self.damper}, file={self.file!r}, "
            f"speed_m_s={self.speed_m_s!r}, sample_rate_hz={self.sample_rate_hz!r}, "
            f"n_samples={self.n_samples})"
        )


# --------------------------------------------------------------------------
# drop test
# --------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, eq=False, repr=False)
class DropTest(_RecordMixin):
    """One free drop of the vehicle from rest (``t = 0`` is the release).

    ``dampers`` lists the legs recorded in the file (ascending, as written in
    the manifest).  The per-damper channels are mappings damper -> array that
    hold only the dampers whose column is present: ``stroke_m`` (compression
    positive), ``main_force_N`` and ``aux_force_N`` (tension positive).
    ``accel_m_s2`` (vertical body acceleration, upward positive, kinematic) is
    ``None`` when the file has no such column.  :meth:`missing_channels` names
    what is absent so callers can say what they could not do.
    """

    kind: ClassVar[str] = "drop"

    id: str
    condition: int
    drop_height_m: float
    sample_rate_hz: float
    dampers: tuple[int, ...]
    time_s: np.ndarray
    stroke_m: Mapping[int, np.ndarray]
    main_force_N: Mapping[int, np.ndarray] = field(default_factory=dict)
    aux_force_N: Mapping[int, np.ndarray] = field(default_factory=dict)
    accel_m_s2: np.ndarray | None = None
    file: str | None = None
    temperature_K: float | None = None
    notes: str | None = None
    repeat: int | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)
    extra_columns: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.id, str):
            raise TypeError(f"id: must be a string, got {self.id!r}")
        _set(self, "condition", _int(self.condition, "condition"))
        _set(self, "drop_height_m", _float(self.drop_height_m, "drop_height_m"))
        _set(self, "sample_rate_hz", _float(self.sample_rate_hz, "sample_rate_hz"))
        if isinstance(self.dampers, (str, bytes)) or not isinstance(self.dampers, Sequence | np.ndarray):
            raise TypeError(f"dampers: must be a sequence of integers, got {self.dampers!r}")
        _set(self, "dampers", tuple(_int(k, "dampers") for k in self.dampers))
        _set(self, "time_s", _frozen_array(self.time_s, "time_s"))
        for name in ("stroke_m", "main_force_N", "aux_force_N"):
            _set(self, name, _array_map(getattr(self, name), name, True))
        if self.accel_m_s2 is not None:
            _set(self, "accel_m_s2", _frozen_array(self.accel_m_s2, "accel_m_s2"))
        _set(self, "file", _opt_str(self.file, "file") or default_file_name(self.id))
        _set(self, "temperature_K", _opt_float(self.temperature_K, "temperature_K"))
        _set(self, "notes", _opt_str(self.notes, "notes"))
        _set(self, "repeat", _opt_int(self.repeat, "repeat"))
        _set(self, "extra", _freeze(self.extra or {}))
        _set(self, "extra_columns", _array_map(self.extra_columns, "extra_columns", False))
        _check_extra_names(self.id, list(self.extra_columns), _DROP_CHANNEL.fullmatch)
        _check_lengths(self.id, self.columns())

    @classmethod
    def new(
        cls,
        id: str,
        condition: int,
        drop_height_m: float,
        time_s: Any,
        stroke_m: Mapping[int, Any],
        *,
        sample_rate_hz: float,
        main_force_N: Mapping[int, Any] | None = None,
        aux_force_N: Mapping[int, Any] | None = None,
        accel_m_s2: Any = None,
        dampers: Sequence[int] | None = None,
        **optional: Any,
    ) -> DropTest:
        """Build a drop test from arrays (no file needed).

        ``dampers`` defaults to the sorted union of the keys of ``stroke_m``,
        ``main_force_N`` and ``aux_force_N``; ``optional`` takes the remaining
        keyword fields (``file``, ``temperature_K``, ``notes``, ``repeat``,
        ``extra``, ``extra_columns``).
        """
        main_force_N = main_force_N or {}
        aux_force_N = aux_force_N or {}
        if dampers is None:
            dampers = sorted({*stroke_m, *main_force_N, *aux_force_N})
        return cls(
            id=id,
            condition=condition,
            drop_height_m=drop_height_m,
            sample_rate_hz=sample_rate_hz,
            dampers=tuple(dampers),
            time_s=time_s,
            stroke_m=stroke_m,
            main_force_N=main_force_N,
            aux_force_N=aux_force_N,
            accel_m_s2=accel_m_s2,
            **optional,
        )

    # -- views -------------------------------------------------------------

    @property
    def n_samples(self) -> int:
        """Number of samples (data rows)."""
        return int(self.time_s.shape[0])

    @property
    def duration_s(self) -> float:
        """``time_s[-1] - time_s[0]`` (0.0 for fewer than two samples)."""
        return float(self.time_s[-1] - self.time_s[0]) if self.n_samples > 1 else 0.0

    def columns(self) -> dict[str, np.ndarray]:
        """Every CSV column, name -> array, in the order the writer uses:
        ``time_s``; per damper ``stroke_m_k, main_force_N_k, aux_force_N_k``;
        ``accel_m_s2``; extra columns.  Per-damper channels of a damper not in
        :attr:`dampers` are included too (the checks then reject them)."""
        cols: dict[str, np.ndarray] = {"time_s": self.time_s}
        keys = sorted({*self.dampers, *self.stroke_m, *self.main_force_N, *self.aux_force_N})
        for k in keys:
            for prefix, chan in (
                ("stroke_m", self.stroke_m),
                ("main_force_N", self.main_force_N),
                ("aux_force_N", self.aux_force_N),
            ):
                if k in chan:
                    cols[f"{prefix}_{k}"] = chan[k]
        if self.accel_m_s2 is not None:
            cols["accel_m_s2"] = self.accel_m_s2
        cols.update(self.extra_columns)
        return cols

    def missing_channels(self) -> tuple[str, ...]:
        """Names of the format's channels this file lacks, in column order,
        e.g. ``("aux_force_N_3", "accel_m_s2")``; ``()`` when complete."""
        missing = []
        for k in self.dampers:
            for prefix, chan in (
                ("stroke_m", self.stroke_m),
                ("main_force_N", self.main_force_N),
                ("aux_force_N", self.aux_force_N),
            ):
                if k not in chan:
                    missing.append(f"{prefix}_{k}")
        if self.accel_m_s2 is None:
            missing.append("accel_m_s2")
        return tuple(missing)

    def __repr__(self) -> str:
        return (
            f"DropTest(id={self.id!r}, condition={self.condition}, dampers={self.dampers}, "
            f"file={self.file!r}, drop_height_m={self.drop_height_m!r}, "
            f"sample_rate_hz={self.sample_rate_hz!r}, n_samples={self.n_samples}, "
            f"missing={self.missing_channels()})"
        )


Test = QuasiStaticTest | DropTest


# --------------------------------------------------------------------------
# dataset
# --------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, eq=False, repr=False)
class Dataset(_RecordMixin):
    """A whole dataset: the manifest's top-level keys and every test, in
    manifest order.

    ``synthetic`` is ``True`` only when the manifest says ``synthetic = true``
    (made by a simulator).  ``extra`` holds unknown top-level manifest keys.
    ``path`` is the folder it was read from (``None`` for an in-memory
    dataset); it is not part of equality.  ``truth.toml`` is never read here;
    see :func:`lsdjax.data.load_truth`.
    """

    name: str
    description: str = ""
    tests: tuple[QuasiStaticTest | DropTest, ...] = ()
    format: str = FORMAT
    synthetic: bool = False
    extra: Mapping[str, Any] = field(default_factory=dict)
    path: Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        tests = tuple(self.tests)
        for t in tests:
            if not isinstance(t, (QuasiStaticTest, DropTest)):
                raise TypeError(f"tests: expected QuasiStaticTest or DropTest, got {type(t).__name__}")
        _set(self, "tests", tests)
        _set(self, "synthetic", bool(self.synthetic))
        _set(self, "extra", _freeze(self.extra or {}))
        if self.path is not None:
            _set(self, "path", Path(self.path))

    def __iter__(self) -> Iterator[QuasiStaticTest | DropTest]:
        return iter(self.tests)

    def __len__(self) -> int:
        return len(self.tests)

    def quasi_static(self, damper: int | None = None) -> tuple[QuasiStaticTest, ...]:
        """Quasi-static tests (of one damper if ``damper`` is given), manifest order."""
        return tuple(
            t
            for t in self.tests
            if isinstance(t, QuasiStaticTest) and (damper is None or t.damper == damper)
        )

    def drops(self, condition: int | None = None) -> tuple[DropTest, ...]:
        """Drop tests (of one landing condition if given), manifest order."""
        return tuple(
            t
            for t in self.tests
            if isinstance(t, DropTest) and (condition is None or t.condition == condition)
        )

    def dampers(self) -> tuple[int, ...]:
        """Sorted damper numbers appearing in any test."""
        return tuple(sorted({k for t in self.tests for k in t.dampers}))

    def get(self, test_id: str) -> QuasiStaticTest | DropTest:
        """The test with this id; :class:`KeyError` naming the known ids otherwise."""
        for t in self.tests:
            if t.id == test_id:
                return t
        known = ", ".join(repr(t.id) for t in self.tests)
        raise KeyError(f"no test with id {test_id!r} in dataset {self.name!r} (ids: {known})")

    def __repr__(self) -> str:
        return (
            f"Dataset(name={self.name!r}, synthetic={self.synthetic}, "
            f"tests={[t.id for t in self.tests]}, path={str(self.path) if self.path else None!r})"
        )
