"""What the command-line tools share: the bundled data, the compilation cache, checked
arguments (output folders, datasets, parameter files), checkpoints, errors.

Every helper here raises :class:`~lsdjax.errors.LsdjaxError` with one line that names the
command-line flag and the path, so a command can check all its arguments before it
simulates anything or touches ``--out``.  Nothing here imports JAX at module level.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from .errors import LsdjaxError, ParameterError, os_reason

if TYPE_CHECKING:  # pragma: no cover
    from .data import Dataset
    from .params import ParameterSet

# The file a checkpoint folder's owner writes first: the run's fingerprint and whether it finished.
META = "meta.json"


def default_data_path() -> Path:
    """The bundled campaign ``data/synthetic-campaign`` (next to the package or at the repository root)."""
    here = Path(__file__).resolve()
    for cand in (here.parent / "data" / "synthetic-campaign", here.parents[2] / "data" / "synthetic-campaign"):
        if (cand / "manifest.toml").exists():
            return cand
    raise LsdjaxError("the bundled campaign data/synthetic-campaign was not found; pass --data DIR")


def enable_compilation_cache() -> None:
    """Use JAX's persistent compilation cache (``$LSDJAX_JAX_CACHE``, default ``~/.cache/lsdjax/jax``).

    The traced programs of the fits and the diagnosis are then kept beside it, in ``<dir>-programs``
    (:mod:`lsdjax.programs`; ``$LSDJAX_PROGRAM_CACHE`` names another folder, ``off`` none), so a
    later process neither traces nor compiles them again.  Each folder is kept within
    ``$LSDJAX_CACHE_MAX_GB`` gigabytes (default 2; ``0``: no limit), the least recently used
    entries removed first (:func:`lsdjax.programs.prune`; JAX's ``jax_compilation_cache_max_size``)."""
    import jax

    from .programs import cache_budget_bytes

    budget = cache_budget_bytes()
    path = os.environ.get("LSDJAX_JAX_CACHE", str(Path.home() / ".cache" / "lsdjax" / "jax"))
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_compilation_cache_max_size", -1 if budget is None else budget)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


# ----------------------------------------------------------------------------- arguments


def check_dataset_out(path: "str | os.PathLike", overwrite: bool, flag: str = "--out",
                      keep: "tuple[str, ...]" = ()) -> Path:
    """Check, before any simulation, that a dataset can be written as the folder ``path``.

    What :func:`lsdjax.data.write_dataset` would refuse is refused now, worded for the
    command line (``flag``, ``--overwrite``): an existing folder without ``overwrite``, a
    folder of measured data (never replaced), a folder holding files that are not part of its
    dataset (other than the names in ``keep``, which the command writes itself), a path that is
    a file.  The parent folder is created when missing and must take new files (the dataset is
    written beside it and renamed into place).  Returns ``path`` as a :class:`Path`.
    """
    from .data import check_target

    out = Path(path)
    parent = out.absolute().parent
    if not parent.exists():
        try:
            parent.mkdir(parents=True)
        except OSError as err:
            raise LsdjaxError(f"{flag} {out}: cannot create the parent folder {parent} ({os_reason(err)})") from None
    try:
        check_target(out, overwrite=overwrite, keep=keep)
    except LsdjaxError as err:
        raise LsdjaxError(f"{flag} {err}" if str(err).startswith(str(out)) else f"{flag} {out}: {err}") from None
    try:
        with tempfile.NamedTemporaryFile(dir=parent, prefix=f".{out.name}.probe-"):
            pass  # the dataset is written in a sibling folder of out, then renamed: the parent must take new files
    except OSError as err:
        raise LsdjaxError(f"{flag} {out}: cannot write there ({os_reason(err)})") from None
    return out


class DatasetArgumentError(LsdjaxError):
    """A dataset given on the command line cannot be used: ``str()`` is ``FLAG PATH: reason``.

    When the dataset breaks the exchange format the reader's :class:`lsdjax.data.RecordingError`
    is kept as ``cause`` (its ``file``, ``where`` and ``what``) and its text follows the prefix.
    """

    def __init__(self, flag: str, path: str, reason: str, cause=None) -> None:
        self.flag, self.path, self.reason, self.cause = str(flag), str(path), str(reason), cause
        super().__init__(self.flag, self.path, self.reason)

    def __str__(self) -> str:
        return f"{self.flag} {self.path}: {self.reason}"

    def __reduce__(self):  # pickling (multiprocessing) keeps the message
        return (type(self), (self.flag, self.path, self.reason, self.cause))


def load_dataset_arg(path: "str | os.PathLike", flag: str = "--data") -> "Dataset":
    """:func:`lsdjax.data.load_dataset` for a command-line argument: errors name ``flag`` and ``path``.

    A missing path says ``--data DIR: no such folder``, a file ``--data DIR: is a file, not a
    dataset folder``, a folder without a manifest ``--data DIR: no dataset there (no
    manifest.toml)``; a dataset that breaks the format raises :class:`DatasetArgumentError`
    whose text is ``--data DIR: `` followed by the reader's ``file, where: what``.
    """
    from .data import RecordingError, load_dataset

    folder = Path(path)
    if not folder.exists():
        raise DatasetArgumentError(flag, folder, "no such folder")
    if not folder.is_dir():
        raise DatasetArgumentError(flag, folder, "is a file, not a dataset folder")
    if not (folder / "manifest.toml").exists():
        raise DatasetArgumentError(flag, folder, "no dataset there (no manifest.toml)")
    try:
        return load_dataset(folder)
    except RecordingError as err:
        raise DatasetArgumentError(flag, folder, str(err), cause=err) from None


def load_parameter_set_arg(path: "str | os.PathLike", flag: str) -> "ParameterSet":
    """:func:`lsdjax.params.load_parameter_set` for a command-line argument (``--params``,
    ``--config``, ``--baseline``): a :class:`ParameterError` whose text starts ``FLAG PATH``
    (``--config x.toml: parameter file not found``, ``--params p.toml [damper.1]: unknown key ...``)."""
    from .params import load_parameter_set

    p = Path(path)
    try:
        return load_parameter_set(p)
    except ParameterError as err:
        text = str(err)
        raise ParameterError(f"{flag} {text}" if text.startswith(str(p)) else f"{flag} {p}: {text}") from None


# ----------------------------------------------------------------------------- checkpoints


def _read_meta(ck: Path) -> "dict | None":
    """The checkpoint folder's meta.json, or None when missing or unreadable."""
    try:
        meta = json.loads((ck / META).read_text())
    except (OSError, ValueError):
        return None
    return meta if isinstance(meta, dict) else None


def _write_meta(ck: Path, meta: dict) -> None:
    """meta.json written whole (temporary file, then rename), so a crash never leaves half of it."""
    tmp = ck / (META + ".tmp")
    tmp.write_text(json.dumps(meta))
    os.replace(tmp, ck / META)


def open_checkpoints(out: Path, options: list, resume: bool, message: Callable[[str], None], *,
                     fresh: bool = False, name: str = ".checkpoints") -> Path:
    """The checkpoint folder ``out/.checkpoints`` of a run with these ``options`` (JSON-able).

    The options' fingerprint (sha256 of their JSON) is kept in ``meta.json`` with a ``done``
    flag, so saved progress is never lost by accident:

    * ``resume`` and checkpoints of a run with the same fingerprint: they are kept and the run
      continues (``message("resuming from ...")``), finished or not;
    * no checkpoints (or an empty folder): the folder is created;
    * checkpoints of a *finished* run (:func:`finish_checkpoints` was called) and no
      ``resume``: they are replaced without ado, so a finished run can simply be run again;
    * checkpoints of an unfinished run without ``resume``, or of any run whose fingerprint
      differs with ``resume``: :class:`LsdjaxError` naming the folder and saying to pass
      ``--resume`` (with the same options) or ``--fresh`` (to discard them) -- unless
      ``fresh``, which deletes them and says so through ``message``.

    ``resume`` and ``fresh`` together are refused.  On return ``meta.json`` says
    ``done = false``; the caller calls :func:`finish_checkpoints` once its outputs are written.
    ``name`` is the folder's name inside ``out`` (``".batches"`` for the sweep).  The caller
    checks ``out`` first (:func:`lsdjax.errors.check_folder`).
    """
    if resume and fresh:
        raise LsdjaxError("--resume and --fresh exclude each other: --resume continues the saved run, --fresh discards it")
    ck = Path(out) / name
    fingerprint = hashlib.sha256(json.dumps(options).encode()).hexdigest()
    present = ck.is_dir() and any(ck.iterdir())
    if ck.exists() and not ck.is_dir():
        raise LsdjaxError(f"{ck} is a file, not a checkpoint folder; remove it or choose another --out")
    meta = _read_meta(ck) if present else None
    same = meta is not None and meta.get("fingerprint") == fingerprint
    done = meta is not None and meta.get("done") is True
    if present and resume and same:
        message(f"resuming from {ck}")
        _write_meta(ck, {**meta, "done": False})
        return ck
    if present and not (done and not resume):
        if not fresh:
            if not resume:
                why = ("holds the checkpoints of an unfinished run" if meta is not None
                       else "holds files but no readable meta.json (an unfinished or foreign run)")
                raise LsdjaxError(f"{ck} {why}: pass --resume with that run's options to continue it, "
                                  "or --fresh to discard its checkpoints")
            why = ("belong to a run with other data or options, or to another version of lsdjax" if meta is not None
                   else "cannot be matched to this run (no readable meta.json)")
            raise LsdjaxError(f"--resume: the checkpoints in {ck} {why}: pass that run's options to continue it, "
                              "or --fresh instead of --resume to discard them")
        message(f"--fresh: discarded the checkpoints in {ck}")
    elif resume and not present:
        message(f"--resume: no checkpoints in {ck}; starting from the beginning")
    shutil.rmtree(ck, ignore_errors=True)
    if ck.exists():
        raise LsdjaxError(f"{ck}: cannot remove the old checkpoints; remove the folder by hand")
    try:
        ck.mkdir(parents=True)
        _write_meta(ck, {"fingerprint": fingerprint, "done": False})
    except OSError as err:
        raise LsdjaxError(f"{ck}: cannot write checkpoints there ({os_reason(err)})") from None
    return ck


def finish_checkpoints(ck: Path) -> None:
    """Mark the run of the checkpoint folder ``ck`` (from :func:`open_checkpoints`) finished.

    Call it after the run's outputs are written: a later run in the same ``--out`` then
    replaces these checkpoints without ``--fresh`` (and ``--resume`` with the same options
    still reuses them).  The files stay; only ``meta.json`` changes (``done = true``).
    """
    ck = Path(ck)
    meta = _read_meta(ck)
    if meta is None:
        raise LsdjaxError(f"{ck}: no {META}; not a checkpoint folder of open_checkpoints")
    _write_meta(ck, {**meta, "done": True})


def checkpoints_finished(ck: Path) -> bool:
    """Whether the checkpoint folder ``ck`` belongs to a finished run (:func:`finish_checkpoints`)."""
    meta = _read_meta(Path(ck))
    return meta is not None and meta.get("done") is True


def run_cli(fn: Callable[[], int], name: str, message: Callable[[str], None],
            interrupted: str = "interrupted: rerun with --resume to continue from the last checkpoint") -> int:
    """Run a command's body: exit status 130 on Ctrl-C, 2 with one clear line on bad input
    (:class:`LsdjaxError`, a recording that breaks the data contract, a file that cannot be
    read); anything else is a bug and keeps its traceback."""
    from .data import RecordingError

    try:
        return fn()
    except KeyboardInterrupt:
        message(interrupted)
        return 130
    except (LsdjaxError, RecordingError, OSError) as err:
        message(f"{name}: error: {err}")
        return 2
