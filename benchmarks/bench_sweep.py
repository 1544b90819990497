"""Sweep throughput: simulated landings per second against batch size, on this machine's devices.

Run by hand:  python benchmarks/bench_sweep.py            (1 device)
              XLA_FLAGS=--xla_force_host_platform_device_count=2 python benchmarks/bench_sweep.py --sizes 256
Each landing: full 3-DOF model, 0.35 s from 1 mm above ground, saved at 2 kHz (lsdjax.sweep's setup),
at the sweep's default tolerance (1e-5) and at a single simulation's (1e-6), side by side.
"""

import argparse
import datetime
import os
import platform
import time

import jax
import numpy as np

import lsdjax as L
from lsdjax import sweep

ap = argparse.ArgumentParser()
ap.add_argument("--sizes", default="1,64,256,1024")
ap.add_argument("--rtols", default="1e-5,1e-6", help="solver tolerances, each at every size (the sweep default first)")
args = ap.parse_args()
pset = L.load_parameter_set("configs/paper.toml")
base = pset.parameters("mean")
print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, JAX devices {len(jax.local_devices())}; {datetime.date.today()}")
print("| per-device batch | devices | rtol | compile+first [s] | run [s] | landings/s |")
print("|---|---|---|---|---|---|")
for size, rtol in ((int(x), float(r)) for x in args.sizes.split(",") for r in args.rtols.split(",")):
    n = size * len(jax.local_devices())
    samples = sweep.draw_samples(pset, n, 0, (0.5, 3.0), (44.5, 44.5))
    out = __import__("pathlib").Path(f"/tmp/bench_sweep_{size}")
    t = time.perf_counter()
    sweep.run_batches(samples, base, batch=size, out_dir=out, resume=False, rtol=rtol)
    t_first = time.perf_counter() - t
    t = time.perf_counter()
    o, ok, *_ = sweep.run_batches(samples, base, batch=size, out_dir=out, resume=False, rtol=rtol)
    t_run = time.perf_counter() - t
    print(f"| {size} | {len(jax.local_devices())} | {rtol:g} | {t_first:.1f} | {t_run:.2f} | {n / t_run:.1f} |", flush=True)
