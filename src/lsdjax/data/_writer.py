"""``write_dataset``: write records as a dataset folder, atomically.

Everything is checked and rendered in memory first, with the reader's own
checks (:mod:`lsdjax.data._manifest`, :mod:`lsdjax.data._checks`), so a
record the reader would refuse is refused here with the same message and
nothing touches the disk.  The files are then written into a hidden sibling
folder ``.<name>.partial-XXXX`` and that folder is renamed onto ``out_dir``
in one step: an interrupted write leaves no partial dataset (at worst a
hidden ``.partial-`` folder, which is removed on any Python-level failure).

An existing folder is replaced only when asked (``overwrite``) and only when it is
a dataset and nothing else (:func:`check_target`): measured data is never replaced
by a synthetic dataset, and a folder holding files that are not part of its dataset
is never replaced at all.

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
from ._errors import LsdjaxError, RecordingError  # lsdjax.errors' base class, through the data layer's one link to it
from ._manifest import MANIFEST, OPTIONAL_KEYS, REQUIRED_KEYS, TOP_LEVEL_KEYS, validate_manifest
from ._reader import TRUTH
from ._records import FORMAT, DropTest, QuasiStaticTest, thaw

__all__ = ["write_dataset", "to_toml_value", "check_target", "DatasetExistsError", "DatasetWriteError"]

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


class DatasetExistsError(LsdjaxError, FileExistsError):
    """The output folder exists and may not be replaced (no ``overwrite``, measured data, or
    files that are not part of a dataset); the message names the folder and the reason."""


class DatasetWriteError(LsdjaxError, OSError):
    """The dataset cannot be written where asked (missing parent, read-only, disk full); the
    message names the output folder and the reason in words, never a temporary name."""


class _ParentMissing(DatasetWriteError, FileNotFoundError):
    """The output folder's parent does not exist."""


OVERWRITE_HINT = "pass overwrite=True (--overwrite on the command line)"


def _dataset_files(folder: Path) -> tuple[bool, set[str]]:
    """``(synthetic, files)`` of the dataset in ``folder``, read leniently from its manifest:
    ``synthetic`` is true only when the manifest says so; ``files`` are the manifest,
    ``truth.toml`` and the file of every ``[[tests]]`` table (relative POSIX paths)."""
    try:
        doc = tomllib.loads((folder / MANIFEST).read_bytes().decode("utf-8-sig"))
    except OSError as err:
        raise DatasetExistsError(f"{folder} holds a {MANIFEST} that cannot be read ({err.strerror or err}); "
                                 "not replacing it") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        reason = " ".join(str(err).split())
        raise DatasetExistsError(f"{folder} holds a {MANIFEST} that is not a readable manifest ({reason}); "
                                 "not replacing it") from None
    tests = doc.get("tests") if isinstance(doc.get("tests"), list) else []
    files = {MANIFEST, TRUTH} | {PurePosixPath(t["file"]).as_posix() for t in tests
                                 if isinstance(t, dict) and isinstance(t.get("file"), str)}
    return doc.get("synthetic") is True, files


def check_target(out_dir: str | os.PathLike[str], *, overwrite: bool, synthetic: bool = True,
                 keep: Sequence[str] = ()) -> None:
    """Refuse, before anything is computed or written, an output folder a dataset may not replace.

    ``out_dir`` may be missing or an empty folder.  An existing dataset folder is replaced
    only with ``overwrite``, and then only if it holds nothing but its dataset's files
    (manifest, ``truth.toml``, the files its ``[[tests]]`` name) and the names in ``keep``
    (files the caller writes itself, e.g. a figure), and -- when the new dataset is
    ``synthetic`` -- only if its manifest says ``synthetic = true``: measured recordings are
    never replaced by a simulation, whatever ``overwrite`` says.  Raises
    :class:`DatasetExistsError` (a :class:`FileExistsError`) naming the folder and the files,
    or :class:`DatasetWriteError` (a :class:`FileNotFoundError`) when the parent folder is
    missing.  Writes nothing.
    """
    out = Path(out_dir)
    if out.exists() or out.is_symlink():
        _check_existing(out, overwrite=overwrite, synthetic=synthetic, keep=keep)
    parent = out.absolute().parent
    if not parent.is_dir():
        raise _ParentMissing(f"{out}: the parent folder {parent} does not exist")


def _check_existing(out: Path, *, overwrite: bool, synthetic: bool, keep: Sequence[str]) -> None:
    """The refusals of :func:`check_target` for an ``out`` that exists."""
    if out.is_symlink():
        raise DatasetExistsError(f"{out} is a symbolic link; not replacing it")
    if not out.is_dir():
        raise DatasetExistsError(f"{out} is a file, not a dataset folder; not replacing it")
    present = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if not p.is_dir() or p.is_symlink())
    if not present and not any(out.iterdir()):
        return  # an empty folder holds nothing to lose
    if not (out / MANIFEST).is_file():
        listed = ", ".join(present[:5]) + (" ..." if len(present) > 5 else "")
        raise DatasetExistsError(f"{out} exists and is not a dataset folder (no {MANIFEST}; holds {listed or 'empty folders'}); "
                                 "not replacing it")
    was_synthetic, files = _dataset_files(out)
    if synthetic and not was_synthetic:
        raise DatasetExistsError(f"{out} holds measured data ({MANIFEST} does not say synthetic = true); "
                                 "a synthetic dataset never replaces it: choose another folder")
    foreign = [f for f in present if f not in files and f not in set(keep)]
    if foreign:
        listed = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise DatasetExistsError(f"{out} holds files that are not part of its dataset ({listed}); not replacing it: "
                                 "move them away or choose another folder")
    if not overwrite:
        raise DatasetExistsError(f"{out} exists; {OVERWRITE_HINT} to replace it")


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
    attachments: Mapping[str, bytes] | None = None,
) -> Path:
    """Write ``tests`` as the dataset folder ``out_dir``; return its path.

    Writes ``manifest.toml`` (``format``, ``name``, ``description``,
    ``synthetic``, the keys of ``extra_manifest``, one ``[[tests]]`` table per
    record with its ``extra`` keys), one CSV per test at ``test.file``, and
    ``truth.toml`` from ``truth`` when given (synthetic datasets only).

    ``synthetic`` must be given: ``True`` for simulator output, whose
    ``description`` must then start with ``"SYNTHETIC"``.

    ``attachments`` (file name -> bytes) are written into the folder with the
    dataset, in the same atomic step (e.g. a figure); a later ``overwrite`` with
    the same attachment names may replace them.

    Raises :class:`RecordingError` if a record breaks the format (same checks
    and messages as :func:`load_dataset`), :class:`ValueError`/:class:`TypeError`
    for bad arguments, :class:`DatasetExistsError` (a :class:`FileExistsError`)
    when :func:`check_target` refuses ``out_dir`` (exists without ``overwrite``;
    not a dataset folder; holds other files; measured data about to be replaced
    by a synthetic dataset), :class:`DatasetWriteError` (an :class:`OSError`;
    :class:`FileNotFoundError` too when the parent folder does not exist) when
    the files cannot be written.  On any failure ``out_dir`` is left as it was.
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
    attachments = dict(attachments or {})
    for rel, data in attachments.items():
        if not isinstance(rel, str) or "/" in rel or rel in ("", ".", "..", MANIFEST, TRUTH) or not isinstance(data, bytes):
            raise ValueError(f"attachment {rel!r}: expected a plain file name (not {MANIFEST} or {TRUTH}) and bytes")
    check_target(out, overwrite=overwrite, synthetic=synthetic, keep=tuple(attachments))
    parent = out.absolute().parent

    files = _render(name, description, tests, synthetic, truth, extra_manifest)
    clash = sorted(set(attachments) & {PurePosixPath(f).as_posix() for f in files})
    if clash:
        raise ValueError(f"attachment {clash[0]!r} has the name of a file of the dataset")

    tmp = parent / f".{out.name}.partial-{secrets.token_hex(4)}"
    try:
        os.mkdir(tmp)
    except OSError as err:  # name the output folder, not the temporary sibling
        raise DatasetWriteError(f"{out}: cannot write the dataset there ({err.strerror or err})") from None
    try:
        for rel, text in files.items():
            _write_file(tmp / rel, text)
        for rel, data in attachments.items():
            (tmp / rel).write_bytes(data)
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
    except OSError as err:  # the reason in words, naming the output folder, not the temporary sibling
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(err, LsdjaxError):
            raise
        raise DatasetWriteError(f"{out}: cannot write the dataset there ({err.strerror or err})") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
