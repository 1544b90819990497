"""The JAX settings lsdjax needs, applied on first import of any of its JAX modules.

* float64 (``jax_enable_x64``): pressures ~1e7 Pa next to volumes ~1e-6 m^3 need it.  The one
  global setting importing lsdjax changes.
* In a ``python -m lsdjax.<command>`` process only (the process is lsdjax's own): the
  environment variable ``EQX_ON_ERROR=nan`` unless already set, before equinox is first
  imported.  Equinox's runtime checks (diffrax's input checks) then return NaN instead of
  calling back to Python; executables with host callbacks are never stored in JAX's persistent
  compilation cache, which the commands use.  lsdjax checks every solve's result code and the
  finiteness of its outputs and raises :class:`lsdjax.SolverError` naming the run, so nothing
  fails silently.  A library user who wants the cache sets the variable before importing
  lsdjax (see :func:`lsdjax.enable_compilation_cache`).
* In such a process too, glibc's malloc arenas capped (:mod:`lsdjax._heap`), before JAX can start
  a thread: glibc fixes its arena limit when a second thread first allocates.
"""

import os
import sys


def _is_lsdjax_command() -> bool:
    """Whether this interpreter was started as ``python -m lsdjax...`` (``sys.orig_argv``, Python 3.10+)."""
    argv = list(getattr(sys, "orig_argv", []))
    return any(a == "-m" and i + 1 < len(argv) and argv[i + 1].split(".")[0] == "lsdjax" for i, a in enumerate(argv))


if _is_lsdjax_command() and "equinox" not in sys.modules:
    os.environ.setdefault("EQX_ON_ERROR", "nan")
if _is_lsdjax_command():
    from . import _heap

    _heap.limit_arenas()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

