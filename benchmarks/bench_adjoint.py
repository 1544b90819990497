"""Reverse-mode gradient cost against the forward solve, for diffrax checkpoint schedules.

Run by hand: python benchmarks/bench_adjoint.py
Loss: sum of squared main-strut force of the 0.04 m drop (0-0.5 s, 2501 saves), mean damper.
"""

import datetime
import os
import platform
import time

import diffrax
import jax
import jax.numpy as jnp

import lsdjax as L

p = L.load_parameter_set("configs/paper.toml").parameters("mean")
system = L.Landing()
ts = jnp.linspace(0, 0.5, 2501)


def make(adjoint, max_steps):
    cfg = L.SolverConfig(max_steps=max_steps)

    def loss(d):
        q = p.replace(damper=d)
        sol = L.solve(system, q, system.initial_state(q, 0.04), 0.0, 0.5, ts, cfg, adjoint=adjoint)
        return jnp.sum(sol.outputs["main_force_N"] ** 2)

    return jax.jit(loss), jax.jit(jax.grad(loss))


def best(f, n=3):
    jax.block_until_ready(f(p.damper))
    out = 1e9
    for _ in range(n):
        t = time.perf_counter()
        jax.block_until_ready(f(p.damper))
        out = min(out, time.perf_counter() - t)
    return out


print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs; {datetime.date.today()}; command: python benchmarks/bench_adjoint.py\n")
print("| adjoint | max_steps | forward [ms] | gradient [ms] | gradient / forward |")
print("|---|---|---|---|---|")
for label, adjoint, ms in (
    ("RecursiveCheckpointAdjoint() (diffrax default schedule)", diffrax.RecursiveCheckpointAdjoint(), 20_000),
    ("RecursiveCheckpointAdjoint(checkpoints=8000)", diffrax.RecursiveCheckpointAdjoint(checkpoints=8000), 20_000),
    ("lsdjax default: checkpoints = max_steps", None, 20_000),
):
    f, g = make(adjoint, ms)
    tf, tg = best(f), best(g)
    print(f"| {label} | {ms} | {tf * 1e3:.1f} | {tg * 1e3:.1f} | {tg / tf:.2f} |")
