"""Base parameter set as a compile-time constant vs as a jit argument (lsdjax.sweep uses the constant).

Run by hand:  python benchmarks/sweep_constant_base.py
Batch of 256 sweep landings (the sweep's own ``_one_landing``), each variant compiled and run twice.
"""
import time, numpy as np, jax, jax.numpy as jnp, equinox as eqx
import lsdjax as L
from lsdjax import sweep
from lsdjax.sweep._program import _one_landing  # the sweep's private per-sample program, measured here
from lsdjax.systems import Landing
pset = L.load_parameter_set("configs/paper.toml"); base = pset.parameters("mean")
n = 256
S = sweep.draw_samples(pset, n, 0, (0.5, 3.0), (44.5, 44.5))
dv = {k: jnp.asarray(v) for k, v in S.damper.items()}
vel = jnp.asarray(S.velocity_m_s); m = jnp.asarray(S.upper_mass_kg)
lnd = Landing()
fa = eqx.filter_jit(lambda l, b, dv, v, m: jax.vmap(lambda x, y, z: _one_landing(l, b, x, y, z))(dv, v, m))
fb = jax.jit(jax.vmap(lambda x, y, z: _one_landing(lnd, base, x, y, z)))
res = {}
for name, f in [("args", lambda: fa(lnd, base, dv, vel, m)), ("const", lambda: fb(dv, vel, m)), ("args2", lambda: fa(lnd, base, dv, vel, m)), ("const2", lambda: fb(dv, vel, m))]:
    t = time.perf_counter(); r = jax.block_until_ready(f()); tc = time.perf_counter() - t
    t = time.perf_counter(); r = jax.block_until_ready(f()); tr = time.perf_counter() - t
    res[name] = np.asarray(r[0])
    print(name, f"first {tc:.1f} s, run {tr:.2f} s, {n / tr:.1f} landings/s", flush=True)
