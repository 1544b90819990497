"""What the command-line tools share: the bundled data, the compilation cache, checkpoints, errors."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Callable

from .errors import LsdjaxError


def default_data_path() -> Path:
    """The bundled campaign ``data/synthetic-campaign`` (next to the package or at the repository root)."""
    here = Path(__file__).resolve()
    for cand in (here.parent / "data" / "synthetic-campaign", here.parents[2] / "data" / "synthetic-campaign"):
        if (cand / "manifest.toml").exists():
            return cand
    raise LsdjaxError("the bundled campaign data/synthetic-campaign was not found; pass --data DIR")


def enable_compilation_cache() -> None:
    """Use JAX's persistent compilation cache (``$LSDJAX_JAX_CACHE``, default ``~/.cache/lsdjax/jax``)."""
    import jax

    path = os.environ.get("LSDJAX_JAX_CACHE", str(Path.home() / ".cache" / "lsdjax" / "jax"))
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def open_checkpoints(out: Path, options: list, resume: bool, message) -> Path:
    """``out/.checkpoints`` for a run with these options (JSON-able): kept on ``resume`` when the
    options match (else an error), emptied otherwise."""
    ck = out / ".checkpoints"
    fingerprint = hashlib.sha256(json.dumps(options).encode()).hexdigest()
    if resume and (ck / "meta.json").exists():
        if json.loads((ck / "meta.json").read_text()).get("fingerprint") != fingerprint:
            raise LsdjaxError(f"--resume: the checkpoints in {ck} belong to a run with other data or options, or to another "
                              "version of lsdjax; run again without --resume")
        message(f"resuming from {ck}")
    else:
        shutil.rmtree(ck, ignore_errors=True)
    ck.mkdir(exist_ok=True)
    (ck / "meta.json").write_text(json.dumps({"fingerprint": fingerprint}))
    return ck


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
