"""The C heap of a long diagnosis: glibc's malloc arenas capped, and freed pages given back.

An addition for memory, not physics.  XLA's CPU runtime allocates from several threads at once (the
batched fits' worker threads and its own pool), and glibc gives each thread that finds an arena busy
an arena of its own (up to eight per core), keeping what is freed in it for later use.  A process that
compiles and runs many programs, stage after stage, so holds the high-water mark of every arena: a new
campaign's diagnosis peaked at 3.1-3.2 GB and never went below it.  With two arenas it peaked at
2.8 GB, no slower (benchmarks/RESULTS.md, twenty-first session).  Elsewhere than glibc both calls do nothing.

glibc fixes its limit on arenas when a second thread first allocates, so a cap set later changes
nothing: a ``python -m lsdjax...`` process sets it on importing lsdjax, before JAX starts its
threads (:mod:`lsdjax._x64`); :func:`lsdjax.diagnose` sets it too, which holds in a process that
has not yet run JAX.  Elsewhere (a notebook), ``MALLOC_ARENA_MAX=2`` in the environment before
Python starts does the same.
"""

from __future__ import annotations

import ctypes
import functools
import os
from typing import Optional

from .errors import LsdjaxError

MALLOC_ARENAS = 2  # default cap on glibc's malloc arenas during a diagnosis
_M_ARENA_MAX = -8  # glibc's mallopt parameter number for the arena cap


@functools.lru_cache(maxsize=1)  # one handle for the process
def _libc() -> Optional[ctypes.CDLL]:
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return None
    return libc if hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim") else None


def env_number(name: str, default, convert=float, what: str = "a number"):
    """``$name`` read with ``convert`` (``default`` where unset or empty); a malformed or negative value
    is refused by name (the memory settings a diagnosis reads from its environment)."""
    text = os.environ.get(name, "")
    if not text:
        return default
    try:
        value = convert(text)
    except ValueError:
        raise LsdjaxError(f"{name}={text!r}: expected {what}") from None
    if not value >= 0:
        raise LsdjaxError(f"{name}={text!r}: expected {what} >= 0")
    return value


def arena_cap() -> int:
    """The cap: ``$LSDJAX_MALLOC_ARENAS`` (a whole number; ``0``: leave glibc's default) or :data:`MALLOC_ARENAS`."""
    return env_number("LSDJAX_MALLOC_ARENAS", MALLOC_ARENAS, int, "a whole number of arenas (0: glibc's default)")


def limit_arenas() -> bool:
    """Cap glibc's malloc arenas at :func:`arena_cap` for the rest of the process (``mallopt(M_ARENA_MAX)``).

    Arenas already made are kept; no new one is made beyond the cap, so threads share them (once a
    second thread has allocated, glibc has fixed its limit and this changes nothing).  Returns whether
    glibc took the cap (False with a cap of 0, or without glibc)."""
    cap = arena_cap()
    libc = _libc()
    if cap == 0 or libc is None:
        return False
    return bool(libc.mallopt(_M_ARENA_MAX, cap))


def trim() -> bool:
    """Give the heap's free pages back to the system (glibc's ``malloc_trim(0)``); whether any were."""
    libc = _libc()
    return bool(libc.malloc_trim(0)) if libc is not None else False
