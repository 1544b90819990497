"""Accuracy and steps of the landing solver over dampers, drop heights, tolerances and controllers.

Run by hand from the repository root (about 10 minutes on 2 cores)::

    python benchmarks/landing_solver_grid.py

For the Table 4 sets (mean, 1-4) and drops from 0.02, 0.04, 0.07, 0.10 and 0.13 m (25
landings), ROS34PW2 at rtol 1e-4, 1.5e-4, 2e-4 and 3e-4 (atol = rtol / 100) with two step-size
controllers: integral-only (``LANDING_SOLVER``'s) and the explicit reference's PI gains
(``pcoeff = icoeff = 0.3``).  For each, the worst main-force / stroke RRMS against a Dopri8
solution at rtol 1e-11, the median and largest step count (accepted + rejected), and the
landings off by more than 1e-3.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

import lsdjax as L

ROOT = Path(__file__).resolve().parent.parent
TS = jnp.linspace(0.0, 0.5, 2501)
SYSTEM = L.Landing()


@eqx.filter_jit
def _run(p, h, cfg):
    sol = L.solve(SYSTEM, p, SYSTEM.initial_state(p, h), 0.0, 0.5, TS, cfg)
    return sol.outputs["main_force_N"], sol.outputs["stroke_m"], sol.num_steps


def _rrms(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)) / np.sqrt(np.mean(np.asarray(b) ** 2)))


def main():
    sets = L.load_parameter_set(ROOT / "configs" / "paper.toml")
    cases = [(name, h) for name in ("mean", "1", "2", "3", "4") for h in (0.02, 0.04, 0.07, 0.10, 0.13)]
    tight = L.SolverConfig(solver="dopri8", rtol=1e-11, atol=1e-13, max_steps=50_000)
    refs = {c: _run(sets.parameters(c[0]), c[1], tight) for c in cases}
    print("| controller | rtol | worst main force / stroke RRMS | steps median / max | landings off by > 1e-3 (RRMS) |")
    print("|---|---|---|---|---|")
    for label, gains in (("integral only (LANDING_SOLVER)", dict(pcoeff=0.0, icoeff=1.0)), ("PI 0.3 / 0.3", dict(pcoeff=0.3, icoeff=0.3))):
        for rtol in (1e-4, 1.5e-4, 2e-4, 3e-4):
            cfg = dataclasses.replace(L.LANDING_SOLVER, rtol=rtol, atol=rtol * 1e-2, **gains)
            worst, steps, bad = 0.0, [], []
            for c in cases:
                f, s, n = _run(sets.parameters(c[0]), c[1], cfg)
                e = max(_rrms(f, refs[c][0]), _rrms(s, refs[c][1]))
                worst, steps = max(worst, e), steps + [int(n)]
                if e > 1e-3:
                    bad.append(f"set {c[0]} {c[1]} m: {e:.3g}")
            print(f"| {label} | {rtol:g} | {worst:.2e} | {int(np.median(steps))} / {max(steps)} | {len(bad)}{': ' + '; '.join(bad) if bad else ''} |",
                  flush=True)


if __name__ == "__main__":
    main()
