"""Where a Levenberg-Marquardt step's time goes: the Jacobian's width, the layout's candidates, the chunk.

Run by hand, nothing else running:
    python benchmarks/step_layout.py                # layouts and widths
    python benchmarks/step_layout.py --chunks 2,4,8 # members per compiled call

The problem is the diagnosis's screening fit of the bundled campaign (``lm_step.screening_problem``), the damper
sets the paper's mean (the costs, not the fit, are measured), members the baseline and ``air_release``.
Three programs are compiled (no persistent cache) and called two at once in threads, as the fits call them:

* ``cost``: one integration of the chunk (what a damping trial costs);
* ``jvp``: the residual and its Jacobian from one forward-mode pass (``lsdjax.optimize.value_and_jacfwd``),
  one tangent per coordinate of the batch width;
* ``step``: ``lsdjax.optimize``'s whole step (the Jacobian pass and the two damping trials).

Default: the chunk of two in four layouts: every screened candidate at the screen's width 5 and at width 2,
and ``air_release`` alone at widths 2 and 5.  ``--chunks``: the layout of ``--effects`` (default
``air_release,body_flexibility``, width 5) with that many members per call (``cost`` and ``jvp`` only).
Prints one line per program: seconds to trace and compile, seconds per call (best of three) and per member.
"""
import argparse
import sys
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import lsdjax  # noqa: F401  (float64)
from lsdjax.catalogue import CATALOGUE
from lsdjax.diagnose import _problem as P
from lsdjax.diagnose import _select as S
from lsdjax.optimize import _make_step, value_and_jacfwd

sys.path.insert(0, str(Path(__file__).parent))
from _machine import describe  # noqa: E402
from lm_step import screening_problem  # noqa: E402


def two_at_once(compiled, args, repeat=3):
    """Seconds per call, two calls at once in threads, best of ``repeat``."""
    best = np.inf
    for _ in range(repeat):
        th = [threading.Thread(target=lambda: jax.block_until_ready(compiled(*args))) for _ in range(2)]
        t = time.perf_counter()
        [x.start() for x in th]
        [x.join() for x in th]
        best = min(best, (time.perf_counter() - t) / 2)
    return best


def programs(layout, args, u0, with_step=True):
    res = S._residual_fn(layout)
    out = [("cost", jax.jit(jax.vmap(lambda u, a: jnp.sum(res(u, a) ** 2))), (u0, args)),
           ("jvp", jax.jit(jax.vmap(lambda u, a: value_and_jacfwd(res, u, a))), (u0, args))]
    if with_step:
        b = len(u0)
        z = np.zeros(b, bool)
        step = jax.jit(_make_step(res, S.RANK_TOL, (1.0, 10.0), 1.5, 1e3, S.FIT_TOL)[0].fn)
        out.append(("step", step, (u0, np.full(b, np.nan), np.full(b, 1e-3), z, z, args)))
    return out


def measure(label, layout, args, u0, chunk, with_step=True):
    for name, fn, a in programs(layout, args, u0, with_step):
        t = time.perf_counter()
        compiled = fn.lower(*a).compile()
        tc = time.perf_counter() - t
        per = two_at_once(compiled, a)
        print(f"| {label} | {name} | {tc:.1f} | {per:.3f} | {per / chunk:.3f} |", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--chunks", help="comma-separated members per call (default: compare layouts at a chunk of two)")
    ap.add_argument("--effects", default="air_release,body_flexibility", help="the layout's candidates with --chunks")
    a = ap.parse_args()
    print(f"- machine: {describe()}; jax {jax.__version__}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"- command: `python benchmarks/step_layout.py{' --chunks ' + a.chunks + ' --effects ' + a.effects if a.chunks else ''}`\n")
    print("| problem | program | trace + compile s | s per call, two at once | s per member |")
    print("|---|---|---|---|---|")
    if a.chunks:
        for chunk in [int(c) for c in a.chunks.split(",")]:
            layout, width, args, u0, _ = screening_problem(None, a.effects, chunk)
            measure(f"{a.effects}, width {width}, chunk {chunk}", layout, args, np.asarray(u0), chunk, with_step=False)
        return
    full = [e for e in CATALOGUE if not CATALOGUE[e].extends]
    _, _, (_, data, _), _, _ = screening_problem(None, "air_release", 2)
    for names, width in ((full, 5), (full, 2), (("air_release",), 2), (("air_release",), 5)):
        layout = P.Layout.of(names)
        member, u0, _ = S.members_arrays(layout, [(), ("air_release",)], width)
        measure(f"{len(names)} candidates, width {width}", layout, (member, data, jnp.asarray(u0)), np.asarray(u0), 2)


if __name__ == "__main__":
    main()
