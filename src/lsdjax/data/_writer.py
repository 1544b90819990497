"""``write_dataset``: write records as a dataset folder, atomically.

Everything is checked and rendered in memory first, with the reader's own
checks (:mod:`lsdjax.data._manifest`, :mod:`lsdjax.data._checks`), so a
record the reader would refuse is refused here with the same message and
nothing touches the disk.  The files are then written into a hidden sibling
folder ``.<name>.partial-XXXX`` and that folder is renamed onto ``out_dir``
in one step: an interrupted write leaves no partial dataset (at worst a
hidden ``.partial-`` folder, which is removed on any Python-level failure).

Floats are written with ``repr(float)``, the shortest text that reads back to
the same 64-bit value, so a write/read round trip is bit-exact.
"""

from __future__ import annotations

import os
import re
import secrets
import shutil
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import tomli_w

from ._checks import check_drop_header, check_quasi_static_header, check_values
from ._errors import RecordingError
from ._manifest import MANIFEST, OPTIONAL_KEYS, REQUIRED_KEYS, TOP_LEVEL_KEYS, validate_manifest
from ._reader import TRUTH
from ._records import FORMAT, DropTest, QuasiStaticTest, thaw

__all__ = ["write_dataset", "to_toml_value"]

_BAD_NAME_CHARS = set("\n\r")


def to_toml_value(value: Any, where: str = "value") -> Any:
    """Plain TOML-writable copy of ``value``: numpy scalars and arrays become
    Python numbers and lists, mappings dicts, tuples lists.  Raises
    :class:`TypeError` for what TOML cannot hold (``None``, objects)."""
    value = thaw(value)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"{where}: TOML keys must be strings, got {k!r}")
            out[k] = to_toml_value(v, f"{where}.{k}")
        return out
    if isinstance(value, (list, tuple)):
        return [to_toml_value(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if value is None:
        raise TypeError(f"{where}: None cannot be written to TOML; leave the key out")
    if isinstance(value, (str, int, float, bool)) or hasattr(value, "isoformat"):
        return value
    raise TypeError(f"{where}: {type(value).__name__} cannot be written to TOML")


def _manifest_table(test: QuasiStaticTest | DropTest) -> dict[str, Any]:
    table: dict[str, Any] = {}
    for key in REQUIRED_KEYS[test.kind]:
        value = test.kind if key == "kind" else getattr(test, key)
        table[key] = list(value) if key == "dampers" else value
    for key in OPTIONAL_KEYS:
        value = getattr(test, key)
        if value is not None:
            table[key] = value
    for key, value in test.extra.items():
        if key in table or key in REQUIRED_KEYS["quasi_static"] + REQUIRED_KEYS["drop"] + OPTIONAL_KEYS:
            raise ValueError(
                f"test {test.id!r}: extra key {key!r} clashes with a key of the format; "
                "set the record's field instead"
            )
        table[key] = to_toml_value(value, f"test {test.id!r} extra {key!r}")
    return table


def _header_cell(name: str) -> str:
    """CSV-quote a column name that holds a comma or a quote."""
    if "," in name or '"' in name:
        return '"' + name.replace('"', '""') + '"'
    return name


def _csv_text(columns: Mapping[str, np.ndarray]) -> str:
    header = ",".join(map(_header_cell, columns))
    lists = [a.tolist() for a in columns.values()]
    body = "\n".join([",".join(map(repr, row)) for row in zip(*lists)])
    return f"{header}\n{body}\n"


def _check_column_names(names: Sequence[str], file: str) -> None:
    seen = set()
    for j, name in enumerate(names, start=1):
        if not isinstance(name, str) or not name or name != name.strip() or _BAD_NAME_CHARS & set(name):
            raise RecordingError(
                file,
                f"line 1, column {j}",
                f"column name {name!r} cannot be written: it must be a non-empty string without "
                "surrounding spaces or line breaks",
            )
        if name in seen:
            raise RecordingError(file, f"line 1, column {name!r}", "duplicated column")
        seen.add(name)


def _render(
    name: str,
    description: str,
    tests: Sequence[QuasiStaticTest | DropTest],
    synthetic: bool,
    truth: Mapping[str, Any] | None,
    extra_manifest: Mapping[str, Any] | None,
) -> dict[str, str]:
    """All files of the dataset, relative path -> text, after every check."""
    doc: dict[str, Any] = {"format": FORMAT, "name": name, "description": description, "synthetic": synthetic}
    for key, value in (extra_manifest or {}).items():
        if key in TOP_LEVEL_KEYS:
            raise ValueError(f"extra_manifest key {key!r} clashes with a key of the format")
        doc[key] = to_toml_value(value, f"extra_manifest {key!r}")
    doc["tests"] = [_manifest_table(t) for t in tests]
    manifest = validate_manifest(doc, default_name=name)

    files: dict[str, str] = {}
    used: dict[str, str] = {}
    for entry, test in zip(manifest.tests, tests):
        file = test.file
        key = PurePosixPath(file).as_posix().lower()  # refuse names that collide on any disk
        if key in used:
            raise RecordingError(
                MANIFEST,
                f"[[tests]] #{entry.index} key 'file'",
                f"test {test.id!r}: file {file!r} is already used by test {used[key]!r}",
            )
        used[key] = test.id
        columns = test.columns()
        names = list(columns)
        _check_column_names(names, file)
        if isinstance(test, QuasiStaticTest):
            check_quasi_static_header(names, file)
        else:
            layout = check_drop_header(names, test.dampers, file)
            if layout.extra != list(test.extra_columns):
                clash = [n for n in test.extra_columns if n not in layout.extra]
                raise RecordingError(
                    file,
                    f"line 1, column {clash[0]!r}",
                    "extra column name is reserved for a channel of the format; rename it",
                )
        check_values(file, test.kind, columns, test.sample_rate_hz)
        files[file] = _csv_text(columns)
    files[MANIFEST] = _dumps(doc)
    if truth is not None:
        files[TRUTH] = tomli_w.dumps(to_toml_value(dict(truth), "truth"))
    return files


_INT_ARRAY = re.compile(r"\[\n((?:    -?\d+,\n)+)\]")


def _dumps(doc: dict[str, Any]) -> str:
    """TOML text, with short integer arrays on one line (``dampers = [1, 2]``)."""
    text = tomli_w.dumps(doc)
    text = _INT_ARRAY.sub(lambda m: "[" + ", ".join(m.group(1).replace(",", " ").split()) + "]", text)
    if tomllib.loads(text) != doc:  # pragma: no cover - guard against the rewrite
        text = tomli_w.dumps(doc)
    return text


def _write_file(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def _is_replaceable(folder: Path) -> bool:
    return folder.is_dir() and not folder.is_symlink() and (
        (folder / MANIFEST).is_file() or not any(folder.iterdir())
    )


def write_dataset(
    out_dir: str | os.PathLike[str],
    name: str,
    description: str,
    tests: Sequence[QuasiStaticTest | DropTest],
    *,
    synthetic: bool,
    truth: Mapping[str, Any] | None = None,
    overwrite: bool = False,
    extra_manifest: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``tests`` as the dataset folder ``out_dir``; return its path.

    Writes ``manifest.toml`` (``format``, ``name``, ``description``,
    ``synthetic``, the keys of ``extra_manifest``, one ``[[tests]]`` table per
    record with its ``extra`` keys), one CSV per test at ``test.file``, and
    ``truth.toml`` from ``truth`` when given (synthetic datasets only).

    ``synthetic`` must be given: ``True`` for simulator output, whose
    ``description`` must then start with ``"SYNTHETIC"``.

    Raises :class:`RecordingError` if a record breaks the format (same checks
    and messages as :func:`load_dataset`), :class:`ValueError`/:class:`TypeError`
    for bad arguments, :class:`FileExistsError` if ``out_dir`` exists and
    ``overwrite`` is false, or if it exists and is neither a dataset folder
    nor empty (never replaced), :class:`FileNotFoundError` if the parent folder
    does not exist.  On any failure ``out_dir`` is left as it was.
    """
    out = Path(out_dir)
    if not isinstance(name, str) or not name.strip():
        raise ValueError("name must be a non-empty string")
    if not isinstance(description, str):
        raise TypeError("description must be a string")
    if not isinstance(synthetic, bool):
        raise TypeError("synthetic must be True or False")
    if synthetic and not description.startswith("SYNTHETIC"):
        raise ValueError(
            'a synthetic dataset\'s description must start with "SYNTHETIC" '
            f"so no one mistakes it for measurements; got {description[:40]!r}"
        )
    if truth is not None and not synthetic:
        raise ValueError("truth.toml belongs to synthetic datasets only; pass synthetic=True")
    if truth is not None and not isinstance(truth, Mapping):
        raise TypeError("truth must be a mapping (it is written as truth.toml)")
    tests = list(tests)
    for t in tests:
        if not isinstance(t, (QuasiStaticTest, DropTest)):
            raise TypeError(f"tests must be QuasiStaticTest or DropTest records, got {type(t).__name__}")
    if out.exists() or out.is_symlink():
        if not overwrite:
            raise FileExistsError(f"{out} exists; pass overwrite=True to replace it")
        if not _is_replaceable(out):
            raise FileExistsError(f"{out} exists and is not a dataset folder (no {MANIFEST}); not replacing it")
    parent = out.absolute().parent
    if not parent.is_dir():
        raise FileNotFoundError(f"parent folder {parent} does not exist")

    files = _render(name, description, tests, synthetic, truth, extra_manifest)

    tmp = parent / f".{out.name}.partial-{secrets.token_hex(4)}"
    os.mkdir(tmp)
    try:
        for rel, text in files.items():
            _write_file(tmp / rel, text)
        if out.exists():
            old = parent / f".{out.name}.old-{secrets.token_hex(4)}"
            os.rename(out, old)
            try:
                os.rename(tmp, out)
            except BaseException:
                os.rename(old, out)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
