"""Side-by-side timings: lsdjax (JAX/diffrax, smooth switches) vs the sharp scipy reference.

Run by hand (not a test), from the repository root::

    /work/venv/bin/python benchmarks/bench_simulator.py [--batch 256] [--small-batch 64] [--repeats 5]

Times, in one run on the current machine (CPU unless JAX finds an accelerator):

1. one drop 0-0.5 s from 0.04 m saved at 5 kHz: JAX compile time, then best of
   ``--repeats`` runs; the sharp scipy reference (RK45 + events) at the same
   rtol/atol (1e-6 / 1e-8 on the scaled state) and at its default 1e-8 / 1e-10;
2. a batch of drops under ``jax.vmap`` (heights 0.03-0.12 m, air content
   +-10 %), per-drop cost against the single drop;
3. the quasi-static test 0-760 s (JAX vs scipy);
4. ``jax.grad`` of ``sum(main_force_N**2)`` with respect to the 8 identified
   parameters in ``p.damper``, against the forward solve.

It prints a markdown block (machine, date, command, versions, table) ready to
paste into ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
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

ROOT = HERE.parent
DROP_TS = np.linspace(0.0, 0.5, 2501)
QS_TS = np.linspace(380.0, 760.0, 11401)


def block(x):
    return jax.block_until_ready(x)


def timed(fn, *args, repeats=1):
    """``(best wall time over repeats, last result)``."""
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = block(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best, out


def compile_time(jitted, *args):
    """Wall time of lowering + compiling ``jitted`` for these arguments (no execution)."""
    t0 = time.perf_counter()
    compiled = jitted.lower(*args).compile()
    return time.perf_counter() - t0, compiled


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--small-batch", type=int, default=64, help="also time this batch size (0: skip)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batch-repeats", type=int, default=2)
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"))
    args = ap.parse_args(argv)
    command = " ".join(shlex.quote(a) for a in [Path(sys.executable).as_posix(), *sys.argv])

    p = L.load_parameter_set(args.config).parameters("mean")
    rows = []  # (what, jax, scipy, ratio/notes)
    notes = []

    # ------------------------------------------------------------------ 1. one drop
    system = L.Landing()
    ts = jnp.asarray(DROP_TS)
    cfg = L.SolverConfig()

    def drop(p, h):
        return L.solve(system, p, system.initial_state(p, h), 0.0, 0.5, ts, cfg)

    drop_jit = jax.jit(drop)
    h0 = jnp.asarray(0.04)
    t_c_drop, drop_c = compile_time(drop_jit, p, h0)
    t_drop, sol = timed(drop_c, p, h0, repeats=args.repeats)
    L.check(sol, "benchmark drop")
    steps, rejected = int(sol.num_steps), int(sol.num_rejected)

    sharp6 = [S.drop_sharp(p, 0.04, DROP_TS, rtol=cfg.rtol, atol=cfg.atol) for _ in range(args.repeats)]
    t_s6 = min(r["wall_s"] for r in sharp6)
    r6 = sharp6[0]
    sharp8 = [S.drop_sharp(p, 0.04, DROP_TS) for _ in range(args.repeats)]
    t_s8 = min(r["wall_s"] for r in sharp8)
    r8 = sharp8[0]
    main_rrms = S.rrms(np.asarray(sol.outputs["main_force_N"]), r8["main_force_N"])
    main_rrms6 = S.rrms(r6["main_force_N"], r8["main_force_N"])
    rows.append(("drop 0-0.5 s, compile", f"{t_c_drop:.2f} s", "-", ""))
    rows.append((f"drop 0-0.5 s, run (best of {args.repeats})", f"{t_drop * 1e3:.1f} ms", f"{t_s6 * 1e3:.0f} ms",
                 f"scipy/JAX = {t_s6 / t_drop:.1f}"))
    rows.append(("  steps (accepted+rejected) / RHS evals / restarts", f"{steps} steps ({steps - rejected} accepted), ~{6 * steps} RHS",
                 f"{r6['steps']} accepted steps, {r6['rhs_evaluations']} RHS, {r6['restarts']} restarts", "rtol 1e-6, atol 1e-8 (scaled), both"))
    rows.append(("drop, sharp reference at rtol 1e-8 / atol 1e-10", "-", f"{t_s8 * 1e3:.0f} ms",
                 f"{r8['steps']} accepted steps, {r8['rhs_evaluations']} RHS, {r8['restarts']} restarts"))
    notes.append(f"JAX steps: diffrax num_steps counts accepted and rejected steps; tsit5 uses 6 RHS evaluations per step (FSAL), "
                 f"plus one per save time for the outputs. Main-force RRMS against the sharp reference at rtol 1e-8: "
                 f"JAX (default widths, rtol 1e-6) {main_rrms:.2e}, sharp at rtol 1e-6 {main_rrms6:.2e}.")
    notes.append(f"sharp events in the drop: {r8['event_counts']}; the RK45 RHS is plain Python floats (one call ~{r6['wall_s'] / r6['rhs_evaluations'] * 1e6:.0f} us incl. solver overhead).")

    # ------------------------------------------------------------------ 2. batch
    def batch_inputs(n):
        rng = np.random.default_rng(0)
        heights = jnp.asarray(np.linspace(0.03, 0.12, n))
        air = jnp.asarray(float(p.damper.air_content) * (1.0 + rng.uniform(-0.1, 0.1, n)))
        return heights, air

    def drop_air(p, h, air):
        return drop(p.replace(air_content=air), h)

    # keep only what a user of a batch would keep, to bound memory: the main force channel
    def batch_fn(p, hs, airs):
        sols = jax.vmap(drop_air, in_axes=(None, 0, 0))(p, hs, airs)
        return sols.outputs["main_force_N"], sols.num_steps, sols.result == diffrax.RESULTS.successful

    batch_jit = jax.jit(batch_fn)
    for n in [args.batch] + ([args.small_batch] if args.small_batch else []):
        hs, airs = batch_inputs(n)
        t_c, batch_c = compile_time(batch_jit, p, hs, airs)
        t_b, (fmain, nsteps, success) = timed(batch_c, p, hs, airs, repeats=args.batch_repeats)
        nsteps = np.asarray(nsteps)
        finite = bool(np.all(np.isfinite(np.asarray(fmain)))) and bool(np.all(np.asarray(success)))
        rows.append((f"vmap batch of {n} drops, compile", f"{t_c:.2f} s", "-", ""))
        rows.append((f"vmap batch of {n} drops, run (best of {args.batch_repeats})", f"{t_b:.2f} s = {t_b / n * 1e3:.1f} ms/drop",
                     f"~{n * t_s6:.1f} s (n x one sharp drop)",
                     f"per-drop vs single JAX drop = {t_b / n / t_drop:.2f}; steps min/median/max {nsteps.min()}/{int(np.median(nsteps))}/{nsteps.max()}"
                     + ("; all solves successful" if finite else "; SOLVER FAILURE or NON-FINITE outputs")))

    # ------------------------------------------------------------------ 3. quasi-static
    qs = L.QuasiStatic()
    qcfg = L.SolverConfig(dt0=1e-3, max_steps=100_000)
    tq = jnp.asarray(QS_TS)
    qs_jit = jax.jit(lambda p: L.solve(qs, p, qs.initial_state(p), 0.0, 760.0, tq, qcfg, jump_ts=qs.jump_times()))
    t_c_qs, qs_c = compile_time(qs_jit, p)
    t_qs, qsol = timed(qs_c, p, repeats=args.repeats)
    L.check(qsol, "benchmark quasi-static")
    rq = [S.quasi_static_sharp(p, QS_TS) for _ in range(args.repeats)]
    t_sq = min(r["wall_s"] for r in rq)
    t_sq_ode = min(r["wall_ode_s"] for r in rq)
    rq = rq[0]
    qs_rrms = S.rrms(np.asarray(qsol.outputs["damper_force_N"]), rq["force_N"])
    rows.append(("quasi-static 0-760 s (11401 saves), compile", f"{t_c_qs:.2f} s", "-", ""))
    rows.append((f"quasi-static, run (best of {args.repeats})", f"{t_qs * 1e3:.1f} ms", f"{t_sq * 1e3:.0f} ms (ODE part {t_sq_ode * 1e3:.1f} ms)",
                 f"scipy/JAX = {t_sq / t_qs:.1f}"))
    rows.append(("  steps / RHS evals / restarts", f"{int(qsol.num_steps)} steps", f"{rq['steps']} steps, {rq['rhs_evaluations']} RHS, {rq['restarts']} restarts",
                 f"force RRMS {qs_rrms:.1e}; scipy time is mostly 11401 brentq pressure solves"))

    # ------------------------------------------------------------------ 4. gradient
    def loss(d, p, h):
        sol = drop(p.replace(damper=d), h)
        return jnp.sum(sol.outputs["main_force_N"] ** 2)

    def fwd_loss(d, p, h):
        return loss(d, p, h)

    fwd_jit = jax.jit(fwd_loss)
    grad_jit = jax.jit(jax.grad(loss))
    t_c_fwd, fwd_c = compile_time(fwd_jit, p.damper, p, h0)
    t_fwd, lval = timed(fwd_c, p.damper, p, h0, repeats=args.repeats)
    t_c_grad, grad_c = compile_time(grad_jit, p.damper, p, h0)
    t_grad, g = timed(grad_c, p.damper, p, h0, repeats=args.repeats)
    gvals = {k: float(getattr(g, k)) for k in L.IDENTIFIED}
    finite = all(np.isfinite(v) for v in gvals.values())
    rows.append(("grad of sum(main_force^2) wrt 8 damper params, compile", f"{t_c_grad:.2f} s (forward loss {t_c_fwd:.2f} s)", "-", ""))
    rows.append((f"grad, run (best of {args.repeats})", f"{t_grad * 1e3:.0f} ms", "-",
                 f"grad/forward = {t_grad / t_fwd:.1f} (forward loss {t_fwd * 1e3:.1f} ms); gradient {'finite' if finite else 'NOT FINITE'}"))
    notes.append("gradient (d loss / d param): " + ", ".join(f"{k} {v:.3e}" for k, v in gvals.items()))

    # ------------------------------------------------------------------ report
    import scipy

    un = platform.uname()
    cpu = platform.processor() or un.processor
    try:
        cpu = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")) + (f" ({cpu})" if cpu else "")
    except (OSError, StopIteration):
        pass
    lines = [
        f"### lsdjax vs sharp scipy reference - {datetime.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')}",
        "",
        f"- machine: {un.system} {un.release} {un.machine}, processor `{cpu or '?'}`, "
        f"os.cpu_count() = {os.cpu_count()}, JAX backend {jax.default_backend()} ({', '.join(str(d) for d in jax.devices())})",
        f"- versions: python {platform.python_version()}, jax {jax.__version__}, diffrax {diffrax.__version__}, "
        f"scipy {scipy.__version__}, numpy {np.__version__}; float64 (jax_enable_x64 = {jax.config.jax_enable_x64})",
        f"- command: `{command}` (from the repository root)",
        "- drop: 3-DOF Landing, mean damper of configs/paper.toml, h = 0.04 m, 0-0.5 s saved at 5 kHz; JAX tsit5 with the "
        "default SolverConfig; scipy RK45 + terminal events/restarts (benchmarks/sharp_reference.py)",
        "",
        "| what | JAX (lsdjax) | scipy sharp reference | ratio / notes |",
        "|---|---|---|---|",
    ]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    lines += [""] + [f"- {n}" for n in notes]
    print("\n".join(lines))


if __name__ == "__main__":
    main()
