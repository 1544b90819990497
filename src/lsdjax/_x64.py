"""Enable float64 in JAX before any lsdjax array is made (pressures ~1e7 Pa next to volumes ~1e-6 m^3)."""

import jax

jax.config.update("jax_enable_x64", True)
