"""The batched Levenberg-Marquardt step: compile time and run time, before and after one integration per iteration.

Run by hand, nothing else running:
    python benchmarks/lm_step.py [--baseline PARAMS.toml] [--effects a,b,...] [--repeat 3]

The problem is the diagnosis's screening fit of the bundled campaign: the catalogue's screened
candidates (or ``--effects``) in one layout, a chunk of two members (the baseline and the first
candidate), the damper sets from ``--baseline`` (a ``params.toml``) or identified by the fit
stages.  Two forms of the step are compiled (no persistent compilation cache) and run:

* ``before``: the step as it was up to 2026-12-18, copied here as the reference: the residual,
  then ``jax.jacfwd`` (which integrates the model again for its own primal), then one cost
  evaluation per damping trial, each a separate copy of the solver in the program, plus a
  separate compiled cost function for the starting cost;
* ``after``: ``lsdjax.optimize``'s step: the residual and its Jacobian from one forward-mode
  pass (no separate primal integration), the starting cost from the first step.

Each compiled step is timed alone and two calls at once in threads (as the diagnosis's fits run
them).

Prints a markdown table: compile seconds (step, cost function), seconds per step call (best of
``--repeat``), their ratios, and the largest difference between the two steps' outputs.
"""
import argparse
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np

import lsdjax  # noqa: F401  (float64)
from lsdjax._cli import default_data_path
from lsdjax.catalogue import CATALOGUE
from lsdjax.data import load_dataset
from lsdjax.diagnose import _problem as P
from lsdjax.diagnose import _select as S
from lsdjax.diagnose._run import baseline_sets
from lsdjax.optimize import _make_step
from lsdjax.params import IDENTIFIED, DamperParams, default_config_path, load_parameter_set

from _machine import describe


def reference_step(residual, ftol, trials, max_step, lam_max, ptol):
    """The step before this change (2026-12-18), for comparison only."""

    def cost_of(u, args):
        r = residual(u, args)
        c = jnp.sum(r * r)
        return jnp.where(jnp.isfinite(c), c, jnp.inf)

    def step(u, cost, lam, done, failed, args):
        r = residual(u, args)
        jac = jax.jacfwd(residual)(u, args)
        jac = jnp.where(jnp.isfinite(jac), jac, 0.0)
        g = jac.T @ r
        h = jac.T @ jac
        d = jnp.diag(h) + 1e-12 * jnp.max(jnp.diag(h)) + 1e-30
        deltas = jnp.stack([jnp.linalg.solve(h + lam * m * jnp.diag(d), -g) for m in trials])
        deltas = deltas * jnp.minimum(1.0, max_step / (jnp.max(jnp.abs(deltas), axis=1, keepdims=True) + 1e-300))
        costs = jnp.stack([cost_of(u + dl, args) for dl in deltas])
        best = jnp.argmin(costs)
        delta, c_new, m_best = deltas[best], costs[best], jnp.asarray(trials)[best]
        u_new = u + delta
        better = c_new < cost
        predicted = cost - jnp.sum((r + jac @ delta) ** 2)
        tiny_step = jnp.max(jnp.abs(delta)) <= 1e-7 * (1.0 + jnp.max(jnp.abs(u)))
        small = (better & (cost - c_new <= ftol * cost)) | (predicted <= ptol * cost) | tiny_step
        u_out = jnp.where(better & ~done, u_new, u)
        c_out = jnp.where(better & ~done, c_new, cost)
        lam_out = jnp.where(better, lam * m_best / 3.0, lam * trials[-1] * 4.0)
        done_out = done | small | (lam_out > lam_max)
        return u_out, c_out, jnp.where(done, lam, lam_out), done_out, failed | ~jnp.isfinite(cost)

    return jax.jit(jax.vmap(step)), jax.jit(jax.vmap(cost_of))


def timed(fn):
    t = time.perf_counter()
    out = fn()
    jax.block_until_ready(out)
    return out, time.perf_counter() - t


def screening_problem(baseline, effects, chunk):
    """The diagnosis's screening fit of the bundled campaign, ``chunk`` members (the baseline, then the
    candidates in turn): ``(layout, width, args, u0, effects)``; the damper sets from the params TOML
    ``baseline`` or identified by the fit stages, the candidates ``effects`` ("a,b") or every screened one."""
    ds = load_dataset(default_data_path())
    base = load_parameter_set(default_config_path()).parameters("mean")
    legs = sorted({d for t in ds.drops() for d in t.stroke_m})
    if baseline:
        given = load_parameter_set(baseline)
        sets = {d: {k: float(getattr(given.dampers[d], k)) for k in IDENTIFIED} for d in legs}
    else:
        sets = baseline_sets(ds, legs, base)
    effects = effects.split(",") if effects else [e for e in CATALOGUE if not CATALOGUE[e].extends]
    records = P.drop_records(ds, legs)
    layout = P.Layout.of(effects)
    width = 1 + max(len(CATALOGUE[e].fit) for e in effects)
    members = ([()] + [(e,) for e in effects])[:chunk]
    members += [members[-1]] * (chunk - len(members))
    data = P.make_data(records, {d: base.replace(damper=DamperParams(**sets[d])) for d in legs})
    member, u0, _ = S.members_arrays(layout, members, width)
    return layout, width, (member, S._batch(data, chunk), jnp.asarray(u0)), u0, effects


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", help="a params.toml with the four dampers' sets (default: identify them)")
    ap.add_argument("--effects", help="comma-separated candidates (default: every screened one)")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    layout, width, args, u0, effects = screening_problem(a.baseline, a.effects, 2)
    residual = S._residual_fn(layout)
    hyper = (S.RANK_TOL, (1.0, 10.0), 1.5, 1e3, S.FIT_TOL)
    u = np.asarray(u0, dtype=np.float64)
    lam, done, failed = np.full(2, 1e-3), np.zeros(2, bool), np.zeros(2, bool)
    rows, outs = [], {}
    variants = (("before", reference_step), ("after", _make_step))
    for label, make in variants:
        step, cost_fn = make(residual, *hyper)
        if label == "before":  # its starting cost comes from a program of its own
            cost_c, t_cost = timed(lambda: cost_fn.lower(u, args).compile())
            cost0 = np.asarray(cost_c(u, args))
        else:  # the first step finds it
            t_cost, cost0 = None, np.full(2, np.nan)
        step_in = (u, cost0, lam, done, failed, args)
        step_c, t_step = timed(lambda: step.lower(*step_in).compile())
        best = np.inf
        for _ in range(a.repeat):
            out, t = timed(lambda: step_c(*step_in))
            best = min(best, t)
        # two calls at once in threads, as the diagnosis's fits run them (WORKERS): seconds per call
        pair = np.inf
        for _ in range(a.repeat):
            th = [threading.Thread(target=lambda: jax.block_until_ready(step_c(*step_in))) for _ in range(2)]
            t = time.perf_counter()
            [x.start() for x in th]
            [x.join() for x in th]
            pair = min(pair, (time.perf_counter() - t) / 2)
        outs[label] = [np.asarray(x) for x in out[:2]]
        rows.append((label, t_step, t_cost, best, pair))
        print(f"{label}: compile step {t_step:.1f} s, cost function {t_cost} s; one step {best:.2f} s, "
              f"two at once {pair:.2f} s per call", flush=True)
    du = max(float(np.max(np.abs(outs["before"][0] - o[0]))) for o in outs.values())
    dc = max(float(np.max(np.abs(outs["before"][1] / o[1] - 1))) for o in outs.values())
    print(f"\n- machine: {describe()}; jax {jax.__version__}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"- command: `python benchmarks/lm_step.py{' --baseline ' + a.baseline if a.baseline else ''}"
          f"{' --effects ' + a.effects if a.effects else ''}`; {len(effects)} candidates in the layout, width {width}, "
          f"a chunk of 2 members, best of {a.repeat} step calls\n")
    print("| step | compile: step (s) | compile: starting cost (s) | compile: both (s) | one step call alone (s) "
          "| per call, two at once (s) |")
    print("|---|---|---|---|---|---|")
    for label, ts, tc, tr, tp in rows:
        print(f"| {label} | {ts:.1f} | {'-' if tc is None else f'{tc:.1f}'} | {ts + (tc or 0.0):.1f} | {tr:.2f} | {tp:.2f} |")
    b = rows[0]
    for f in rows[1:]:
        print(f"| before / {f[0]} | {b[1] / f[1]:.2f} | | {(b[1] + b[2]) / f[1]:.2f} | {b[3] / f[3]:.2f} | {b[4] / f[4]:.2f} |")
    print(f"\nlargest difference from before after one step: u {du:.2e}, relative cost {dc:.2e}")


if __name__ == "__main__":
    main()
