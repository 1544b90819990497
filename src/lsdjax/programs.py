"""Compiled programs kept across processes: traced once, loaded by every later process.

JAX's persistent compilation cache saves XLA's compilation, never the tracing and lowering
before it, and for the identification's programs (a Levenberg-Marquardt step through a diffrax
solve, in forward mode, vmapped over dampers) those are most of a warm process's time
(benchmarks/RESULTS.md).  :func:`jit` is :func:`jax.jit` for functions called with positional
array arguments, plus a disk cache of the traced program: on a miss the function is exported
(:func:`jax.export.export`, StableHLO) and serialized; a later process with the same key
deserializes it instead of tracing.

The key is a digest of everything the traced program can depend on:

* the source of every module of the lsdjax package, the versions of JAX and the libraries it is
  traced through, the platform, JAX's numerics flags, and the ``EQX_``/``LSDJAX_`` environment
  (equinox's error mode changes the program);
* the function itself, walked: its code, defaults and closure, recursively through the functions,
  classes, dataclasses (every field, static or not), containers and arrays (their bytes) it holds;
* the arguments' structure and their shapes and dtypes.

A function that holds anything the walk cannot describe exactly (an object of an unknown type, a
function from outside lsdjax and the libraries above, whose source is not in the key) gets no
disk entry: it is jitted as by :func:`jax.jit`.  The disk cache is on where JAX's persistent
compilation cache is (beside it, ``<dir>-programs``) or where ``$LSDJAX_PROGRAM_CACHE`` names a
folder (``off``: never).  An entry is written whole or not at all (a temporary file renamed), so
processes running at once can share the folder.

The folder is kept within a budget (``$LSDJAX_CACHE_MAX_GB``, default :data:`CACHE_MAX_GB`; ``0``:
unbounded), as JAX's compilation cache is by :func:`lsdjax.enable_compilation_cache`: after an entry
is written, the least recently used entries (by modification time, refreshed whenever an entry is
loaded) are removed until the folder holds at most 80 % of it.  Every new lsdjax version or
record length writes new entries, so without a budget the folder would only grow.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import importlib.metadata
import os
import re
import tempfile
import threading
import types
from pathlib import Path
from typing import Callable, Optional

import jax
import numpy as np

__all__ = ["jit", "cache_dir", "explain", "Program"]

# Packages whose functions may be walked into a key: lsdjax (its source is in the key) and the
# libraries whose versions are.
_TRUSTED = ("lsdjax", "jax", "jaxlib", "equinox", "diffrax", "optax", "lineax", "optimistix", "numpy", "jaxtyping",
            "functools", "builtins", "math", "operator")
_VERSIONED = ("jax", "jaxlib", "equinox", "diffrax", "optax", "lineax", "optimistix", "numpy")


class _Opaque(Exception):
    """The walk met something it cannot describe exactly: no disk entry for this function."""


CACHE_MAX_GB = 2.0  # default budget of the program folder and of JAX's compilation cache, each
BUDGET_VARIABLE = "LSDJAX_CACHE_MAX_GB"


def cache_budget_bytes() -> Optional[int]:
    """The budget of each cache folder in bytes: ``$LSDJAX_CACHE_MAX_GB`` (default :data:`CACHE_MAX_GB`),
    ``None`` for ``0`` (unbounded).  Raises :class:`lsdjax.LsdjaxError` naming the variable for a value
    that is not a number of gigabytes >= 0."""
    raw = os.environ.get(BUDGET_VARIABLE, "").strip()
    if not raw:
        return int(CACHE_MAX_GB * 1e9)
    try:
        gb = float(raw)
    except ValueError:
        gb = float("nan")
    if not (gb >= 0.0 and gb < float("inf")):
        from .errors import LsdjaxError

        raise LsdjaxError(f"{BUDGET_VARIABLE}={raw!r}: expected a number of gigabytes >= 0 (0: no limit)")
    return None if gb == 0.0 else int(gb * 1e9)


def prune(folder: Path, budget_bytes: Optional[int]) -> list[Path]:
    """Remove the least recently used entries of ``folder`` (``*.jaxexport`` by modification time) until
    it holds at most 80 % of ``budget_bytes``, if it holds more than that budget; returns what was
    removed.  An entry another process removes first, or cannot be removed, is passed over."""
    if budget_bytes is None:
        return []
    entries = []
    for p in folder.glob("*.jaxexport"):
        try:
            st = p.stat()
        except OSError:
            continue
        entries.append((st.st_mtime, st.st_size, p))
    total = sum(size for _, size, _ in entries)
    if total <= budget_bytes:
        return []
    removed = []
    for _, size, p in sorted(entries, key=lambda e: e[0]):
        if total <= 0.8 * budget_bytes:
            break
        try:
            p.unlink()
        except OSError:
            continue
        total -= size
        removed.append(p)
    return removed


def cache_dir() -> Optional[Path]:
    """The folder of exported programs: ``$LSDJAX_PROGRAM_CACHE`` (``off``/empty: none), else
    ``<JAX's compilation cache dir>-programs`` when that cache is on, else none."""
    env = os.environ.get("LSDJAX_PROGRAM_CACHE")
    if env is not None:
        return None if env.strip().lower() in ("", "0", "off", "none", "false") else Path(env)
    jdir = jax.config.jax_compilation_cache_dir
    return Path(str(jdir).rstrip("/\\") + "-programs") if jdir else None


@functools.lru_cache(maxsize=1)
def _environment_digest() -> str:
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    for name in _VERSIONED:
        try:
            h.update(f"{name}={importlib.metadata.version(name)};".encode())
        except importlib.metadata.PackageNotFoundError:
            h.update(f"{name}=-;".encode())
    dev = jax.devices()[0]
    h.update(f"{dev.platform};{getattr(dev, 'device_kind', '')};".encode())
    for flag in ("jax_enable_x64", "jax_default_matmul_precision", "jax_numpy_rank_promotion", "jax_numpy_dtype_promotion"):
        h.update(f"{flag}={getattr(jax.config, flag, None)!r};".encode())
    for k in sorted(os.environ):
        if (k.startswith("EQX_") or k.startswith("LSDJAX_")) and not k.endswith("_CACHE") and k != BUDGET_VARIABLE:
            h.update(f"{k}={os.environ[k]};".encode())
    return h.hexdigest()


def _trusted(module: Optional[str]) -> bool:
    return bool(module) and module.split(".")[0] in _TRUSTED


def _code(code: types.CodeType, out: list) -> None:
    out += ["code", code.co_name, code.co_code, code.co_names, code.co_varnames, code.co_freevars]
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            _code(c, out)
        else:
            out.append(repr(c))


def _walk(x, out: list, seen: set, avals: bool) -> None:
    """Append an exact description of ``x`` to ``out``; arrays by their bytes, or by shape and dtype
    only where ``avals`` (the arguments, whose values the program does not hold)."""
    if avals and type(x) in (bool, int, float, complex):  # an argument: traced as an array of its type, not its value
        out.append(("scalar", type(x).__name__))
        return
    if x is None or isinstance(x, (bool, int, float, complex, str, bytes)):
        out.append((type(x).__name__, repr(x)))
        return
    if isinstance(x, (np.ndarray, np.generic, jax.Array)):
        a = np.asarray(x)
        weak = bool(getattr(x, "weak_type", False))
        out.append(("array", a.dtype.str, a.shape, weak) if avals else ("array", a.dtype.str, a.shape, weak, a.tobytes()))
        return
    if id(x) in seen:
        out.append("cycle")
        return
    seen = seen | {id(x)}
    if isinstance(x, (tuple, list)):
        out.append((type(x).__name__, len(x)))
        if type(x) not in (tuple, list) and not (isinstance(x, tuple) and hasattr(x, "_fields")):
            raise _Opaque(type(x).__qualname__)
        for v in x:
            _walk(v, out, seen, avals)
        return
    if isinstance(x, dict):
        if type(x) is not dict:
            raise _Opaque(type(x).__qualname__)
        out.append(("dict", len(x)))
        for k in sorted(x, key=repr):
            _walk(k, out, seen, avals)
            _walk(x[k], out, seen, avals)
        return
    if type(x) is object:  # a sentinel default (jax.vmap's axis_name): compared by identity, holds nothing
        out.append("sentinel")
        return
    if isinstance(x, enum.Enum):
        out.append(("enum", type(x).__module__, type(x).__qualname__, x.name))
        return
    if isinstance(x, type):
        if not _trusted(x.__module__):
            raise _Opaque(x.__qualname__)
        out.append(("class", x.__module__, x.__qualname__))
        return
    if isinstance(x, types.ModuleType):
        if not _trusted(x.__name__):
            raise _Opaque(x.__name__)
        out.append(("module", x.__name__))
        return
    if isinstance(x, functools.partial):
        out.append("partial")
        _walk(x.func, out, seen, avals)
        _walk(x.args, out, seen, avals)
        _walk(dict(x.keywords), out, seen, avals)
        return
    if isinstance(x, types.MethodType):
        out.append("method")
        _walk(x.__func__, out, seen, avals)
        _walk(x.__self__, out, seen, avals)
        return
    if isinstance(x, types.FunctionType):
        if not _trusted(x.__module__):
            raise _Opaque(f"{x.__module__}.{x.__qualname__}")
        out.append(("function", x.__module__, x.__qualname__))
        _code(x.__code__, out)
        _walk(x.__defaults__, out, seen, avals)
        _walk(x.__kwdefaults__, out, seen, avals)
        for name, cell in zip(x.__code__.co_freevars, x.__closure__ or ()):
            try:
                v = cell.cell_contents
            except ValueError:  # an empty cell: a name assigned later in the enclosing function
                out.append("empty cell")
                continue
            try:
                _walk(v, out, seen, avals)
            except _Opaque as e:
                raise _Opaque(f"{x.__qualname__}.{name} > {e}") from None
        return
    if isinstance(x, (types.BuiltinFunctionType, np.ufunc)):
        if not _trusted(getattr(x, "__module__", None) or "builtins"):
            raise _Opaque(repr(x))
        out.append(("builtin", getattr(x, "__module__", None), x.__name__))
        return
    if dataclasses.is_dataclass(x):  # equinox modules included: every field, static or not
        if not _trusted(type(x).__module__):
            raise _Opaque(type(x).__qualname__)
        out.append(("dataclass", type(x).__module__, type(x).__qualname__))
        for f in dataclasses.fields(x):
            out.append(f.name)
            try:
                _walk(getattr(x, f.name, None), out, seen, avals)
            except _Opaque as e:
                raise _Opaque(f"{type(x).__qualname__}.{f.name} > {e}") from None
        return
    wrapped = getattr(x, "__wrapped__", None)
    if wrapped is not None and _trusted(type(x).__module__):  # jax's jit objects: the function they wrap
        out.append(("wrapper", type(x).__module__, type(x).__qualname__))
        _walk(wrapped, out, seen, avals)
        return
    raise _Opaque(type(x).__qualname__)


def explain(fn: Callable) -> Optional[str]:
    """Why ``fn`` gets no disk entry (the path to what the walk cannot describe), or ``None`` if it can."""
    try:
        _walk(fn, [], set(), False)
    except _Opaque as e:
        return str(e)
    return None


def _digest(x, avals: bool = False) -> Optional[str]:
    out: list = []
    try:
        _walk(x, out, set(), avals)
    except _Opaque:
        return None
    return hashlib.sha256(repr(out).encode()).hexdigest()


def _aval(x):
    """``x``'s shape and dtype, weakly typed where jax.jit would take it so (a Python scalar, a weak array)."""
    weak = getattr(x, "weak_type", type(x) in (int, float, complex))
    return jax.ShapeDtypeStruct(np.shape(x), jax.numpy.result_type(x), weak_type=bool(weak))


class Program:
    """``fn`` compiled as by ``jax.jit(fn)``, its traced form kept on disk (see the module docstring).

    Call it with positional arguments (pytrees of arrays); its outputs are ``fn``'s.  One traced
    program per argument structure, shapes and dtypes, as jax.jit's.
    """

    def __init__(self, fn: Callable):
        self.fn = fn
        self._jitted = jax.jit(fn)
        self._key: "Optional[str] | bool" = False  # False: not computed yet; None: fn cannot be keyed
        self._refused = False  # jax.export refused fn once (equinox's checks as host callbacks): a trace each time
        self._loaded: dict = {}
        self._lock = threading.Lock()
        functools.update_wrapper(self, fn)

    def __call__(self, *args):
        folder = cache_dir()
        if folder is None:
            return self._jitted(*args)
        leaves, treedef = jax.tree_util.tree_flatten(args)
        sig = (treedef, tuple(_aval(v) for v in leaves))
        call = self._loaded.get(sig)
        if call is None:
            with self._lock:
                call = self._loaded.get(sig)
                if call is None:
                    call = self._loaded[sig] = self._program(folder, args, treedef, sig[1])
        return call(*leaves)

    def _program(self, folder: Path, args, treedef, avals) -> Callable:
        """The callable on the flattened arguments: loaded from ``folder``, else exported and saved;
        ``jax.jit`` of ``fn`` where the function or its arguments cannot be keyed or exported."""
        plain = lambda *leaves: self._jitted(*jax.tree_util.tree_unflatten(treedef, leaves))  # noqa: E731
        if self._key is False:
            self._key = _digest(self.fn)
        structure = _digest(args, avals=True)
        if self._key is None or structure is None or self._refused:
            return plain
        key = hashlib.sha256(f"{_environment_digest()}|{self._key}|{structure}".encode()).hexdigest()
        name = re.sub(r"[^A-Za-z0-9_]", "", getattr(self.fn, "__name__", ""))[:40] or "program"  # a file name
        path = folder / f"{name}-{key[:40]}.jaxexport"
        try:
            exported = jax.export.deserialize(bytearray(path.read_bytes()))
            _touch(path)  # recently used: the last to be pruned
        except Exception:  # no entry yet, or a damaged one: traced (again) and written
            exported = None
        if exported is None:
            def flat(*leaves):
                return self.fn(*jax.tree_util.tree_unflatten(treedef, leaves))

            flat.__name__ = flat.__qualname__ = name  # JAX's logs and profiles name the program as jax.jit would
            try:
                exported = jax.export.export(jax.jit(flat))(*avals)
            except Exception:  # something jax.export refuses (a host callback): jitted as usual, and not tried again
                self._refused = True
                return plain
            try:
                blob = exported.serialize()
            except Exception:  # outputs of a structure the format cannot carry: this process only
                blob = None
            if blob is not None:
                _write(path, blob)
                prune(folder, cache_budget_bytes())

        def call(*leaves):
            return exported.call(*leaves)

        call.__name__ = call.__qualname__ = name
        return jax.jit(call)


def _touch(path: Path) -> None:
    try:
        os.utime(path)
    except OSError:
        pass  # a read-only cache folder: the entry's age stays its writing time


def _write(path: Path, blob: bytes) -> None:
    """``blob`` to ``path`` whole (a temporary file in the same folder, renamed), or not at all."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(blob)
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
    except OSError:
        pass  # an unwritable cache folder costs the next process a trace, nothing else


def jit(fn: Callable) -> Program:
    """``jax.jit(fn)`` whose traced program is kept on disk across processes (:class:`Program`)."""
    return Program(fn)
