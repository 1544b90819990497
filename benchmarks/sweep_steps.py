"""What sets a sweep landing's cost: solver steps against the sampled inputs.

Run by hand:  python benchmarks/sweep_steps.py [--n 256] [--rtol 1e-5]
Draws ``n`` samples as ``lsdjax.sweep`` does (velocity 0.5-3.0 m/s, mass 40-50 kg), counts each
landing's solver steps, and prints the correlation of the step count with every input and the
padding waste of vmapped blocks of 32 in random order and in order of velocity.
"""

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import lsdjax as L
from lsdjax import sweep
from lsdjax.solver import SolverConfig, solve
from lsdjax.systems import Landing

ap = argparse.ArgumentParser()
ap.add_argument("--n", type=int, default=256)
ap.add_argument("--rtol", type=float, default=sweep.RTOL)
args = ap.parse_args()
pset = L.load_parameter_set("configs/paper.toml")
base = pset.parameters("mean")
S = sweep.draw_samples(pset, args.n, 0, (0.5, 3.0), (40.0, 50.0))
landing = Landing()


def steps(dvals, velocity, mass):
    from lsdjax.params import DamperParams, VehicleParams
    import dataclasses

    d = DamperParams(**{**{f.name: getattr(base.damper, f.name) for f in dataclasses.fields(DamperParams)}, **dvals})
    vf = {f.name: getattr(base.vehicle, f.name) for f in dataclasses.fields(VehicleParams)}
    p = base.replace(damper=d, vehicle=VehicleParams(**{**vf, "upper_mass_kg": mass}))
    ts = jnp.linspace(0.0, sweep.HORIZON_S, int(sweep.HORIZON_S * sweep.SAVE_HZ) + 1)
    sol = solve(landing, p, landing.initial_state(p, sweep.GAP_M, velocity), 0.0, sweep.HORIZON_S, ts,
                SolverConfig(rtol=args.rtol, atol=args.rtol * 1e-2))
    return sol.num_steps


st = np.asarray(jax.jit(jax.vmap(steps))({k: jnp.asarray(v) for k, v in S.damper.items()}, jnp.asarray(S.velocity_m_s),
                                         jnp.asarray(S.upper_mass_kg)))
print(f"rtol {args.rtol:g}, n {args.n}: steps min {st.min()} median {np.median(st):.0f} max {st.max()}")
cols = {"velocity_m_s": S.velocity_m_s, "upper_mass_kg": S.upper_mass_kg, **{k: np.log(v) for k, v in S.damper.items()}}
for name, x in cols.items():
    print(f"  correlation with {name:28s} {np.corrcoef(x, st)[0, 1]:+.2f}")
m = (args.n // 32) * 32
for label, order in (("random order", np.arange(m)), ("by velocity", np.argsort(S.velocity_m_s[:m], kind="stable"))):
    blocks = st[order].reshape(-1, 32)
    print(f"  blocks of 32, {label}: work / useful work = {(blocks.max(axis=1) * 32).sum() / blocks.sum():.3f}")
