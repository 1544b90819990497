"""The Levenberg-Marquardt step's damping trials: one integration per trial, or one batched over them.

Run by hand, nothing else running:
    python benchmarks/lm_trials.py [--baseline PARAMS.toml] [--effects a,b,...] [--repeat 3] [--chunk 2]

The problem is the diagnosis's screening fit of the bundled campaign (as in ``lm_step.py``): the
candidates in one layout, a chunk of members (the baseline and the first candidates), the damper
sets from ``--baseline`` or identified by the fit stages, the diagnosis's two damping trials
(1 and 10).  Two forms of the step, each traced, lowered and compiled in this process with no
persistent compilation cache, then run:

* ``per trial``: ``lsdjax.optimize``'s step: each trial's cost a separate integration in the program;
* ``batched``: the same step with the trials' costs from one integration vmapped over them (tried
  in the twenty-second session to trace and compile the model once less; not taken: RESULTS.md).

Prints a markdown table: seconds to trace and lower, to compile, per step call (best of
``--repeat``, alone and two calls at once in threads, as the fits run them), their ratios, and
the largest difference between the two steps' outputs.
"""
import argparse
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np

import lsdjax  # noqa: F401  (float64)
from lsdjax.diagnose import _select as S
from lsdjax.optimize import _make_step, value_and_jacfwd

from _machine import describe
from lm_step import screening_problem, timed


def batched_trials_step(residual, ftol, trials, max_step, lam_max, ptol):
    """The step with the damping trials' costs from one integration batched over them, for comparison only."""
    trial_factors = jnp.asarray(trials, dtype=jnp.float64)

    def cost_of(u, args):
        r = residual(u, args)
        c = jnp.sum(r * r)
        return jnp.where(jnp.isfinite(c), c, jnp.inf)

    def step(u, cost, lam, done, failed, args):
        r, jac = value_and_jacfwd(residual, u, args)
        here = jnp.sum(r * r)
        valid = jnp.isfinite(here)
        here = jnp.where(valid, here, jnp.inf)
        jac = jnp.where(jnp.isfinite(jac), jac, 0.0)
        g = jac.T @ r
        h = jac.T @ jac
        d = jnp.diag(h) + 1e-12 * jnp.max(jnp.diag(h)) + 1e-30
        deltas = jax.vmap(lambda m: jnp.linalg.solve(h + lam * m * jnp.diag(d), -g))(trial_factors)
        deltas = deltas * jnp.minimum(1.0, max_step / (jnp.max(jnp.abs(deltas), axis=1, keepdims=True) + 1e-300))
        costs = jax.vmap(cost_of, in_axes=(0, None))(u[None, :] + deltas, args)
        best = jnp.argmin(costs)
        delta, c_new, m_best = deltas[best], costs[best], trial_factors[best]
        u_new = u + delta
        better = valid & (c_new < here)
        predicted = here - jnp.sum((r + jac @ delta) ** 2)
        tiny_step = jnp.max(jnp.abs(delta)) <= 1e-7 * (1.0 + jnp.max(jnp.abs(u)))
        small = (better & (here - c_new <= ftol * here)) | (predicted <= ptol * here) | tiny_step
        u_out = jnp.where(better & ~done, u_new, u)
        c_out = jnp.where(done, cost, jnp.where(better, c_new, here))
        lam_out = jnp.where(better, lam * m_best / 3.0, lam * trials[-1] * 4.0)
        done_out = done | small | (lam_out > lam_max) | ~valid
        return u_out, c_out, jnp.where(done, lam, lam_out), done_out, failed | ~valid, here

    return jax.jit(jax.vmap(step))


def per_trial_step(residual, *hyper):
    """``lsdjax.optimize``'s step, jitted plainly (not through the program cache)."""
    return jax.jit(_make_step(residual, *hyper)[0].fn)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", help="a params.toml with the four dampers' sets (default: identify them)")
    ap.add_argument("--effects", help="comma-separated candidates (default: every screened one)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--chunk", type=int, default=2, help="members per call (the diagnosis's CHUNK)")
    a = ap.parse_args()
    layout, width, args, u0, effects = screening_problem(a.baseline, a.effects, a.chunk)
    b = a.chunk
    residual = S._residual_fn(layout)
    hyper = (S.RANK_TOL, (1.0, 10.0), 1.5, 1e3, S.FIT_TOL)
    step_in = (np.asarray(u0, dtype=np.float64), np.full(b, np.nan), np.full(b, 1e-3), np.zeros(b, bool), np.zeros(b, bool), args)
    rows, outs = [], {}
    for label, make in (("per trial", per_trial_step), ("batched", batched_trials_step)):
        step = make(residual, *hyper)
        lowered, t_lower = timed(lambda: step.lower(*step_in))
        compiled, t_compile = timed(lambda: lowered.compile())
        alone = pair = np.inf
        for _ in range(a.repeat):
            out, t = timed(lambda: compiled(*step_in))
            alone = min(alone, t)
        for _ in range(a.repeat):  # two calls at once in threads, as the fits run them (WORKERS): seconds per call
            th = [threading.Thread(target=lambda: jax.block_until_ready(compiled(*step_in))) for _ in range(2)]
            t = time.perf_counter()
            [x.start() for x in th]
            [x.join() for x in th]
            pair = min(pair, (time.perf_counter() - t) / 2)
        outs[label] = [np.asarray(x) for x in out]
        rows.append((label, t_lower, t_compile, alone, pair))
        print(f"{label}: trace+lower {t_lower:.1f} s, compile {t_compile:.1f} s; one call {alone:.2f} s, "
              f"two at once {pair:.2f} s per call", flush=True)
    ref, new = outs["per trial"], outs["batched"]
    du = float(np.max(np.abs(ref[0] - new[0])))
    dc = float(np.max(np.abs(ref[1] / new[1] - 1)))
    print(f"\n- machine: {describe()}; jax {jax.__version__}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"- command: `python benchmarks/lm_trials.py{' --baseline ' + a.baseline if a.baseline else ''}"
          f"{' --effects ' + a.effects if a.effects else ''} --chunk {a.chunk}`; {len(effects)} candidates in the layout, "
          f"width {width}, damping trials 1 and 10, best of {a.repeat} step calls\n")
    print("| step | trace + lower (s) | XLA compile (s) | one call alone (s) | per call, two at once (s) |")
    print("|---|---|---|---|---|")
    for label, tl, tc, tr, tp in rows:
        print(f"| {label} | {tl:.1f} | {tc:.1f} | {tr:.2f} | {tp:.2f} |")
    p, q = rows
    print(f"| per trial / batched | {p[1] / q[1]:.2f} | {p[2] / q[2]:.2f} | {p[3] / q[3]:.2f} | {p[4] / q[4]:.2f} |")
    print(f"\nlargest difference after one step: u {du:.2e}, relative cost {dc:.2e}")


if __name__ == "__main__":
    main()
