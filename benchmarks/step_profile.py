"""Where a landing's steps go: steps per phase for three solvers and the fastest mode per phase.

Run by hand from the repository root::

    python benchmarks/step_profile.py [--height 0.04] [--set mean]

For the 3-DOF drop from rest (0-0.5 s, saved at 5 kHz) it prints, as markdown:

1. accepted and rejected steps in each phase (free fall, touchdown, compression to the
   peak stroke, rebound, settling) for Tsit5 (the explicit reference, ``SolverConfig()``),
   Kvaerno5 with diffrax's default root finder at the same tolerances, and ROS34PW2
   (``lsdjax.solver.LANDING_SOLVER``), with each one's wall time and main-force / stroke
   RRMS against a tight Dopri8 solution;
2. per phase, the eigenvalue of the scaled vector field's Jacobian with the largest modulus
   (what bounds an explicit step: Tsit5 is stable for |h lambda| up to about 3.5 along
   the imaginary axis) and the states that carry most of its eigenvector.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import shlex
import sys
import time
from pathlib import Path

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

import lsdjax as L

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import describe  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TS = jnp.linspace(0.0, 0.5, 2501)
STATE_NAMES = ["yc", "vc", "xf", "vxf", "yf", "vyf", "P1", "P2", "Vv1", "Vv2", "Q"]


def _scaled_field(system, params, y0):
    scale = jax.tree_util.tree_map(lambda a, b: jnp.broadcast_to(jnp.asarray(b, dtype=jnp.float64), jnp.shape(a)), y0, system.scale(params))
    sflat, _ = ravel_pytree(scale)
    _, unravel = ravel_pytree(y0)

    def f(t, z):
        dy, _ = system.rates(t, unravel(z * sflat), params)
        return ravel_pytree(dy)[0] / sflat

    return f, sflat, unravel


@eqx.filter_jit
def _steps(system, params, y0, solver, controller):
    f, sflat, _ = _scaled_field(system, params, y0)
    z0 = ravel_pytree(y0)[0] / sflat
    sol = diffrax.diffeqsolve(diffrax.ODETerm(lambda t, z, a: f(t, z)), solver, 0.0, 0.5, 1e-6, z0, saveat=diffrax.SaveAt(steps=True),
                              stepsize_controller=controller, max_steps=20_000, throw=False)
    return sol.ts, sol.stats["num_rejected_steps"]


def phases(drop):
    """Phase boundaries (s) from a drop's outputs: touchdown, +15 ms, peak stroke, end of rebound."""
    h = L.headline_numbers(drop)
    t, s = drop["time_s"], drop["stroke_m"]
    im = int(np.argmax(s))
    ir = im + int(np.argmin(s[im:]))
    return [("free fall", 0.0, h["touchdown_time_s"]), ("touchdown (15 ms)", h["touchdown_time_s"], h["touchdown_time_s"] + 0.015),
            ("compression to peak stroke", h["touchdown_time_s"] + 0.015, float(t[im])), ("rebound", float(t[im]), float(t[ir])),
            ("settling", float(t[ir]), 0.5)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--height", type=float, default=0.04)
    ap.add_argument("--set", default="mean", help="parameter set of configs/paper.toml (mean, 1-4)")
    args = ap.parse_args(argv)
    command = " ".join(shlex.quote(a) for a in ["python", *sys.argv])
    p = L.load_parameter_set(ROOT / "configs" / "paper.toml").parameters(args.set)
    system = L.Landing()
    y0 = system.initial_state(p, args.height)
    # one tight solution: the reference outputs and the states at which the Jacobian is taken
    sol = L.solve(system, p, y0, 0.0, 0.5, TS, L.SolverConfig(solver="dopri8", rtol=1e-11, atol=1e-13, max_steps=50_000))
    tight = {k: np.asarray(v) for k, v in sol.outputs.items() if k != "state"}
    tight["time_s"] = np.asarray(TS)
    bounds = phases(tight)
    ref_cfg = L.SolverConfig()
    solvers = {
        "Tsit5 (SolverConfig())": (ref_cfg, diffrax.Tsit5()),
        "Kvaerno5 (same tolerances, diffrax's root finder)": (L.SolverConfig(solver="kvaerno5"), diffrax.Kvaerno5()),
        "ROS34PW2 (LANDING_SOLVER)": (L.LANDING_SOLVER, L.ROS34PW2()),
    }
    rows = []
    for name, (cfg, solver) in solvers.items():
        controller = diffrax.PIDController(rtol=cfg.rtol, atol=cfg.atol, pcoeff=cfg.pcoeff, icoeff=cfg.icoeff)
        ts, rejected = _steps(system, p, y0, solver, controller)
        ts = np.asarray(ts)
        ts = ts[np.isfinite(ts)]
        sim = L.Simulation(p, solver=dataclasses.replace(cfg, max_steps=50_000))
        sim.drop(args.height)
        t0 = time.perf_counter()
        drop = sim.drop(args.height)
        wall = time.perf_counter() - t0
        per_phase = [int(np.sum((ts > a) & (ts <= b))) for _, a, b in bounds]
        rr = {k: np.sqrt(np.mean((drop[k] - tight[k]) ** 2)) / np.sqrt(np.mean(tight[k] ** 2)) for k in ("main_force_N", "stroke_m")}
        rows.append((name, per_phase, len(ts), int(rejected), wall, rr))

    f, sflat, _ = _scaled_field(system, p, y0)
    jac = jax.jit(jax.vmap(jax.jacfwd(f, argnums=1)))
    z = jax.vmap(lambda y: ravel_pytree(y)[0])(sol.outputs["state"]) / sflat
    jacs = np.asarray(jac(TS, z))
    names = STATE_NAMES + [f"effect state {i}" for i in range(jacs.shape[1] - len(STATE_NAMES))]
    modes = []
    for label, a, b in bounds:
        idx = np.nonzero((np.asarray(TS) >= a) & (np.asarray(TS) <= b))[0]
        best = None
        for i in idx[:: max(1, len(idx) // 40)]:
            w, v = np.linalg.eig(jacs[i])
            k = int(np.argmax(np.abs(w)))
            if best is None or abs(w[k]) > abs(best[0]):
                best = (w[k], np.abs(v[:, k]))
        lam, vec = best
        top = np.argsort(-vec)[:3]
        modes.append((label, lam, ", ".join(names[j] for j in top)))

    print(f"### Steps per phase of a landing - {datetime.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')}")
    print()
    print(f"- machine: {describe()}, JAX {jax.default_backend()}; jax {jax.__version__}, diffrax {diffrax.__version__}")
    print(f"- command: `{command}`; set {args.set}, drop from {args.height} m, 0-0.5 s")
    print()
    print("| solver | " + " | ".join(f"{lab} ({a:.3f}-{b:.3f} s)" for lab, a, b in bounds) + " | total (rejected) | wall time | main force / stroke RRMS |")
    print("|---|" + "---|" * len(bounds) + "---|---|---|")
    for name, per_phase, total, rej, wall, rr in rows:
        print(f"| {name} | " + " | ".join(str(n) for n in per_phase)
              + f" | {total} ({rej}) | {wall * 1e3:.0f} ms | {rr['main_force_N']:.1e} / {rr['stroke_m']:.1e} |")
    print()
    print("| phase | fastest eigenvalue (1/s) | |lambda| / (2 pi) | its largest states (scaled) | Tsit5 step bound 3.5/|lambda| |")
    print("|---|---|---|---|---|")
    for label, lam, top in modes:
        print(f"| {label} | {lam.real:.3g} {lam.imag:+.3g}j | {abs(lam) / (2 * np.pi):.0f} Hz | {top} | {3.5 / abs(lam) * 1e6:.0f} us |")


if __name__ == "__main__":
    main()
