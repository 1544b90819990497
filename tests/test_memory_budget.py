"""Compiled programs are released between a diagnosis's stages only above the memory budget."""

import jax
import pytest

from lsdjax.diagnose import _run
from lsdjax.errors import LsdjaxError


@jax.jit
def _double(x):
    return 2.0 * x


def _cached() -> int:
    return _double._cache_size()


def test_programs_are_kept_below_the_budget_and_released_above_it(monkeypatch):
    assert jax.config.jax_compilation_cache_dir  # set by conftest, as the command line sets it
    rss = _run.resident_gb()
    assert rss is not None and rss > 0.01  # Linux: the VmRSS line is read
    _double(1.0)
    monkeypatch.setenv("LSDJAX_MEMORY_BUDGET_GB", str(rss + 100.0))
    assert _run.release_compiled() is False and _cached() == 1
    monkeypatch.setenv("LSDJAX_MEMORY_BUDGET_GB", "0")
    assert _run.release_compiled() is True and _cached() == 0


def test_an_unreadable_budget_is_refused_by_name(monkeypatch):
    monkeypatch.setenv("LSDJAX_MEMORY_BUDGET_GB", "lots")
    with pytest.raises(LsdjaxError, match="LSDJAX_MEMORY_BUDGET_GB='lots'"):
        _run.memory_budget_gb()
    monkeypatch.setenv("LSDJAX_MEMORY_BUDGET_GB", "-1")
    with pytest.raises(LsdjaxError, match=">= 0"):
        _run.memory_budget_gb()
    monkeypatch.delenv("LSDJAX_MEMORY_BUDGET_GB")
    assert _run.memory_budget_gb() == _run.MEMORY_BUDGET_GB


def test_the_heap_cap_is_read_from_the_environment_and_refused_by_name(monkeypatch):
    import platform

    from lsdjax import _heap

    monkeypatch.delenv("LSDJAX_MALLOC_ARENAS", raising=False)
    assert _heap.arena_cap() == _heap.MALLOC_ARENAS
    monkeypatch.setenv("LSDJAX_MALLOC_ARENAS", "0")
    assert _heap.arena_cap() == 0 and _heap.limit_arenas() is False  # 0: glibc's default left alone
    monkeypatch.setenv("LSDJAX_MALLOC_ARENAS", "16")
    glibc = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"
    assert _heap.limit_arenas() is glibc  # mallopt accepts the cap where there is glibc
    assert isinstance(_heap.trim(), bool)
    for bad, needle in (("two", "whole number of arenas"), ("-1", ">= 0"), ("2.5", "whole number")):
        monkeypatch.setenv("LSDJAX_MALLOC_ARENAS", bad)
        with pytest.raises(LsdjaxError, match=needle):
            _heap.arena_cap()
