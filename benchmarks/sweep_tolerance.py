"""What the sweep's solver tolerance does to its samples and statistics.

Run by hand:
    python -m lsdjax.sweep --n 10000 --batch 256 --rtol 1e-6 --out /tmp/sw_tight
    python -m lsdjax.sweep --n 10000 --batch 256 --rtol 1e-5 --out /tmp/sw_loose
    python benchmarks/sweep_tolerance.py /tmp/sw_tight /tmp/sw_loose
Prints, per output, the per-sample relative difference and each statistic's change against the
Monte Carlo standard error of the mean.
"""

import sys

import numpy as np

a, b = (np.load(f"{d}/samples.npz") for d in sys.argv[1:3])
assert np.array_equal(a["velocity_m_s"], b["velocity_m_s"]), "the two sweeps must use the same samples (seed, n)"
n = len(a["ok"])
for j, name in enumerate(list(a["output_names"])[:5]):
    x, y = a["outputs"][:, j], b["outputs"][:, j]
    rel = np.abs(y / x - 1)
    se = np.std(x, ddof=1) / np.sqrt(n)
    print(f"{name:18s} per sample: median {np.median(rel):.1e}, worst {rel.max():.1e};  mean moved {np.mean(y) - np.mean(x):+.3g} "
          f"(MC s.e. {se:.3g}); std {np.std(y) - np.std(x):+.3g}; q01 {np.quantile(y, .01) - np.quantile(x, .01):+.3g}; "
          f"q99 {np.quantile(y, .99) - np.quantile(x, .99):+.3g}")
