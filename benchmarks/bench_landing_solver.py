"""Side by side in one run: the explicit reference (Tsit5) and the landing solver (ROS34PW2).

Run by hand from the repository root, nothing else running::

    python benchmarks/bench_landing_solver.py [--batch 256] [--repeats 7]

For the 3-DOF drop of the mean damper from 0.04 m (0-0.5 s saved at 5 kHz) it times, for
``SolverConfig()`` (Tsit5, rtol 1e-6) and ``LANDING_SOLVER`` (ROS34PW2, rtol 1e-4):

1. one drop (compile, then the best of ``--repeats`` runs, the two solvers interleaved) and the
   sharp scipy reference (``benchmarks/sharp_reference.py``, RK45 + events, rtol 1e-6);
2. a vmapped batch of ``--batch`` drops (heights 0.03-0.12 m, air content +-10 %), per drop;
3. ``jax.jacfwd`` of the main force with respect to the 8 identified parameters
   (``diffrax.ForwardMode``: what the fits' Levenberg-Marquardt steps do) and ``jax.grad``
   of ``sum(main_force^2)`` (reverse mode), against the forward solve;
4. the main force and stroke RRMS of each against a tight Dopri8 solution.

It prints a markdown block (machine, date, command, table) for ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import datetime
import shlex
import sys
import time
from pathlib import Path

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

import lsdjax as L

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import sharp_reference as S  # noqa: E402
from _machine import describe  # noqa: E402

TS = jnp.linspace(0.0, 0.5, 2501)
NAMES = list(L.IDENTIFIED)


def _best(fns, repeats):
    """Best wall time of each zero-argument function, the functions interleaved ``repeats`` times."""
    best = {k: np.inf for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            best[k] = min(best[k], time.perf_counter() - t0)
    return best


def _compiled(fn, *args):
    t0 = time.perf_counter()
    c = jax.jit(fn).lower(*args).compile()
    return c, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    command = " ".join(shlex.quote(a) for a in ["python", *sys.argv])
    p = L.load_parameter_set(HERE.parent / "configs" / "paper.toml").parameters("mean")
    system = L.Landing()
    configs = {"Tsit5": L.SolverConfig(), "ROS34PW2": L.LANDING_SOLVER}
    x0 = jnp.asarray([float(getattr(p.damper, k)) for k in NAMES])

    def drop(cfg, params, h, adjoint=None):
        return L.solve(system, params, system.initial_state(params, h), 0.0, 0.5, TS, cfg, adjoint=adjoint)

    def force(cfg, logx, adjoint=None):
        params = p.replace(**{k: jnp.exp(logx[i]) * x0[i] for i, k in enumerate(NAMES)})
        return drop(cfg, params, 0.04, adjoint).outputs["main_force_N"]

    tight = drop(L.SolverConfig(solver="dopri8", rtol=1e-11, atol=1e-13, max_steps=50_000), p, 0.04)
    rng = np.random.default_rng(0)
    hs = jnp.asarray(np.linspace(0.03, 0.12, args.batch))
    airs = jnp.asarray(float(p.damper.air_content) * (1.0 + rng.uniform(-0.1, 0.1, args.batch)))
    z = jnp.zeros(len(NAMES))
    results, fns = {}, {}
    for name, cfg in configs.items():
        one, t_one = _compiled(lambda pp, h, cfg=cfg: drop(cfg, pp, h), p, 0.04)
        sol = one(p, 0.04)
        batch, t_batch = _compiled(lambda hs, airs, cfg=cfg: jax.vmap(
            lambda h, a: (lambda s: (s.outputs["main_force_N"], s.num_steps, s.result))(drop(cfg, p.replace(air_content=a), h)))(hs, airs), hs, airs)
        bf, bsteps, bres = batch(hs, airs)
        jac, t_jac = _compiled(jax.jacfwd(lambda x, cfg=cfg: force(cfg, x, diffrax.ForwardMode())), z)
        grad, t_grad = _compiled(jax.grad(lambda x, cfg=cfg: jnp.sum(force(cfg, x) ** 2)), z)
        loss, _ = _compiled(lambda x, cfg=cfg: jnp.sum(force(cfg, x) ** 2), z)
        g = np.asarray(grad(z))
        rr = {k: float(S.rrms(np.asarray(sol.outputs[k]), np.asarray(tight.outputs[k]))) for k in ("main_force_N", "stroke_m")}
        ok = bool(np.all(np.asarray(bres == diffrax.RESULTS.successful))) and bool(np.all(np.isfinite(np.asarray(bf))))
        results[name] = dict(steps=int(sol.num_steps), rejected=int(sol.num_rejected), rr=rr, compile=(t_one, t_batch, t_jac, t_grad),
                             bsteps=np.asarray(bsteps), ok=ok, grad_finite=bool(np.all(np.isfinite(g))))
        fns[(name, "one")] = lambda one=one: one(p, 0.04)
        fns[(name, "loss")] = lambda loss=loss: loss(z)
        fns[(name, "jac")] = lambda jac=jac: jac(z)
        fns[(name, "grad")] = lambda grad=grad: grad(z)
        fns[(name, "batch")] = lambda batch=batch: batch(hs, airs)
    single = _best({k: v for k, v in fns.items() if k[1] != "batch"}, args.repeats)
    batched = _best({k: v for k, v in fns.items() if k[1] == "batch"}, 2)
    sharp = min(S.drop_sharp(p, 0.04, np.asarray(TS), rtol=1e-6, atol=1e-8)["wall_s"] for _ in range(3))

    print(f"### Landing solver side by side - {datetime.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')}")
    print()
    print(f"- machine: {describe()}, JAX backend {jax.default_backend()}; "
          f"jax {jax.__version__}, diffrax {diffrax.__version__}, numpy {np.__version__}")
    print(f"- command: `{command}`; mean damper, 0.04 m, 0-0.5 s at 5 kHz; best of {args.repeats} interleaved runs "
          f"(batch: best of 2); sharp scipy reference (RK45 + events, rtol 1e-6): {sharp * 1e3:.0f} ms")
    print()
    print("| | Tsit5 (SolverConfig()) | ROS34PW2 (LANDING_SOLVER) | ratio Tsit5 / ROS34PW2 |")
    print("|---|---|---|---|")
    a, b = results["Tsit5"], results["ROS34PW2"]
    print(f"| steps (rejected) | {a['steps']} ({a['rejected']}) | {b['steps']} ({b['rejected']}) | {a['steps'] / b['steps']:.2f} |")
    print(f"| main force / stroke RRMS vs Dopri8 1e-11 | {a['rr']['main_force_N']:.1e} / {a['rr']['stroke_m']:.1e} | "
          f"{b['rr']['main_force_N']:.1e} / {b['rr']['stroke_m']:.1e} | |")
    for key, label in (("one", "one drop"), ("loss", "forward loss"), ("jac", "jacfwd, 8 parameters"), ("grad", "grad, 8 parameters")):
        ta, tb = single[("Tsit5", key)], single[("ROS34PW2", key)]
        print(f"| {label} | {ta * 1e3:.1f} ms | {tb * 1e3:.1f} ms | {ta / tb:.2f} |")
    print(f"| one drop vs the scipy reference (scipy / JAX) | {sharp / single[('Tsit5', 'one')]:.1f}x | {sharp / single[('ROS34PW2', 'one')]:.1f}x | |")
    for name in configs:
        r = results[name]
        print(f"| {name}: jacfwd / forward, grad / forward | {single[(name, 'jac')] / single[(name, 'loss')]:.2f}, "
              f"{single[(name, 'grad')] / single[(name, 'loss')]:.2f} | | |" if name == "Tsit5" else
              f"| {name}: jacfwd / forward, grad / forward | | {single[(name, 'jac')] / single[(name, 'loss')]:.2f}, "
              f"{single[(name, 'grad')] / single[(name, 'loss')]:.2f} | |")
    ta, tb = batched[("Tsit5", "batch")] / args.batch, batched[("ROS34PW2", "batch")] / args.batch
    print(f"| vmapped batch of {args.batch}, per drop | {ta * 1e3:.2f} ms (steps {a['bsteps'].min()}-{a['bsteps'].max()}) | "
          f"{tb * 1e3:.2f} ms (steps {b['bsteps'].min()}-{b['bsteps'].max()}) | {ta / tb:.2f} |")
    print(f"| batch per drop vs the scipy reference | {sharp / ta:.0f}x | {sharp / tb:.0f}x | |")
    print(f"| compile: one drop, batch, jacfwd, grad (s) | {', '.join(f'{t:.1f}' for t in a['compile'])} | "
          f"{', '.join(f'{t:.1f}' for t in b['compile'])} | |")
    print(f"| all batch solves successful and finite; gradient finite | {a['ok']}; {a['grad_finite']} | {b['ok']}; {b['grad_finite']} | |")


if __name__ == "__main__":
    main()
