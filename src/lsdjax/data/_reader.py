"""``load_dataset``: read a dataset folder whole, or not at all."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ._checks import check_drop_header, check_quasi_static_header, check_values
from ._csv import decode_text, parse_csv
from ._errors import RecordingError
from ._manifest import MANIFEST, TestEntry, parse_toml, validate_manifest
from ._records import Dataset, DropTest, QuasiStaticTest

__all__ = ["load_dataset", "load_truth", "read_bytes", "TRUTH"]

TRUTH = "truth.toml"


def read_bytes(path: Path, file: str, missing: str) -> bytes:
    """All bytes of ``path``; any OS failure becomes RecordingError(file, ...)."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise RecordingError(file, "", missing) from None
    except IsADirectoryError:
        raise RecordingError(file, "", f"is a folder, not a file ({path})") from None
    except PermissionError:
        raise RecordingError(file, "", f"cannot read the file: permission denied ({path})") from None
    except OSError as exc:
        raise RecordingError(file, "", f"cannot read the file: {exc.strerror or exc} ({path})") from None


def _load_test(folder: Path, entry: TestEntry) -> QuasiStaticTest | DropTest:
    k = entry.keys
    file = k["file"]
    raw = read_bytes(
        folder / file,
        file,
        f"file not found in {str(folder)!r} (named by test {k['id']!r}, [[tests]] #{entry.index} of {MANIFEST})",
    )
    names, data = parse_csv(decode_text(raw, file), file)
    # Column views; the record constructor makes one contiguous read-only copy each.
    columns = {name: data[:, j] for j, name in enumerate(names)}
    common: dict[str, Any] = {
        "id": k["id"],
        "file": file,
        "sample_rate_hz": k["sample_rate_hz"],
        "temperature_K": k.get("temperature_K"),
        "notes": k.get("notes"),
        "repeat": k.get("repeat"),
        "extra": entry.extra,
    }
    if entry.kind == "quasi_static":
        extra_cols = check_quasi_static_header(names, file)
        check_values(file, "quasi_static", columns, k["sample_rate_hz"])
        return QuasiStaticTest(
            damper=k["damper"],
            speed_m_s=k["speed_m_s"],
            time_s=columns["time_s"],
            stroke_m=columns["stroke_m"],
            force_N=columns["force_N"],
            extra_columns={n: columns[n] for n in extra_cols},
            **common,
        )
    layout = check_drop_header(names, k["dampers"], file)
    check_values(file, "drop", columns, k["sample_rate_hz"])
    return DropTest(
        condition=k["condition"],
        drop_height_m=k["drop_height_m"],
        dampers=k["dampers"],
        time_s=columns["time_s"],
        stroke_m={d: columns[c] for d, c in layout.stroke_m.items()},
        main_force_N={d: columns[c] for d, c in layout.main_force_N.items()},
        aux_force_N={d: columns[c] for d, c in layout.aux_force_N.items()},
        accel_m_s2=columns["accel_m_s2"] if layout.accel else None,
        extra_columns={n: columns[n] for n in layout.extra},
        **common,
    )


def load_dataset(path: str | os.PathLike[str]) -> Dataset:
    """Read the dataset folder ``path`` (exchange format version 1).

    The manifest is checked first, then every test file in manifest order.
    Any departure from the format raises :class:`RecordingError` naming the
    file, the place and the fault; nothing is repaired, and no partial
    dataset is ever returned.  ``truth.toml`` is not read (see
    :func:`load_truth`).

    Returns a :class:`Dataset` of immutable records holding float64 arrays.
    """
    folder = Path(path)
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "no such folder"
        raise RecordingError(MANIFEST, "", f"cannot read the dataset: {str(folder)!r} {what}")
    raw = read_bytes(folder / MANIFEST, MANIFEST, f"no {MANIFEST} in {str(folder)!r}: not a dataset folder")
    try:
        doc = parse_toml(raw, MANIFEST)
        manifest = validate_manifest(doc, default_name=folder.resolve().name)
        tests = [_load_test(folder, entry) for entry in manifest.tests]
    except RecordingError:
        raise
    except (ValueError, TypeError, OverflowError) as exc:  # defensive
        raise RecordingError(MANIFEST, "", f"unexpected problem reading the dataset: {exc}") from None
    return Dataset(
        path=folder,
        name=manifest.name,
        description=manifest.description,
        format=manifest.format,
        tests=tuple(tests),
        synthetic=manifest.synthetic,
        extra=manifest.extra,
    )


def load_truth(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The parsed ``truth.toml`` of a synthetic dataset, or ``None`` if absent.

    Only tests and grading reports may use it; fitting and diagnosis never do.
    Invalid TOML or non-UTF-8 bytes raise :class:`RecordingError`.
    """
    file = Path(path) / TRUTH
    if not file.exists():
        return None
    return parse_toml(read_bytes(file, TRUTH, f"no {TRUTH}"), TRUTH)
