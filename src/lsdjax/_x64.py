"""JAX settings every lsdjax JAX module needs, applied on first import.

* float64 (pressures ~1e7 Pa next to volumes ~1e-6 m^3 need it).
* ``EQX_ON_ERROR=nan`` unless the user set it: equinox's runtime checks then return NaN
  instead of calling back to Python. Executables with host callbacks are never stored
  in JAX's persistent compilation cache, so without this every run recompiles. lsdjax
  checks every solve's result code and the finiteness of its outputs and raises a
  :class:`lsdjax.SolverError` naming the run, so nothing fails silently. (Must be set
  before equinox is first imported.)
"""

import os

os.environ.setdefault("EQX_ON_ERROR", "nan")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
