"""Where a warm ``lsdjax.identify`` spends its time: JAX tracing, XLA compilation, the rest.

Run by hand (twice: the first run fills the persistent compilation cache, the second is the warm
one reported).  Profiles one identification of the bundled campaign with cProfile and prints the
time inside JAX's tracing (``pjit._trace_for_jit``), inside XLA's compiler
(``compiler.backend_compile_and_load``: a cache miss) and in total.  The compilation cache saves
the second, never the first.

    python benchmarks/trace_share.py [--dampers all] [--stages qs,drop] [--by-function]

``--by-function``: also JAX's own timings (``jax.monitoring`` events) of tracing, lowering to
StableHLO and compiling, per traced function, largest first.  With the program cache on
(:mod:`lsdjax.programs`, the default where the compilation cache is) a second run loads the
identification's programs and traces only the small ones around them; ``LSDJAX_PROGRAM_CACHE=off``
shows what every process traced before.
"""

import argparse
import collections
import cProfile
import os
import pstats
import time
from datetime import date
from pathlib import Path

from _machine import describe

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("EQX_ON_ERROR", "nan")  # as the command lines: the compiled solves can be cached

import jax  # noqa: E402

import lsdjax as L  # noqa: E402


def cumulative(stats: pstats.Stats, file_part: str, name: str) -> tuple[float, int]:
    """Cumulative seconds and primitive calls of the functions named ``name`` in a file containing ``file_part``."""
    total, calls = 0.0, 0
    for (file, _, fn), (cc, _, _, ct, _) in stats.stats.items():
        if fn == name and file_part in file:
            total += ct
            calls += cc
    return total, calls


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dampers", default="all")
    ap.add_argument("--stages", default="qs,drop")
    ap.add_argument("--by-function", action="store_true")
    args = ap.parse_args()
    events = collections.defaultdict(lambda: [0.0, 0])

    def listen(event, seconds, **kw):
        if event.startswith("/jax/core/compile/"):
            row = events[(event.rsplit("/", 1)[1].replace("_duration", ""), kw.get("fun_name", "?"))]
            row[0] += seconds
            row[1] += 1

    jax.monitoring.register_event_duration_secs_listener(listen)
    L.enable_compilation_cache()
    prof = cProfile.Profile()
    t = time.perf_counter()
    prof.enable()
    L.identify(ROOT / "data" / "synthetic-campaign", dampers=args.dampers, stages=args.stages.split(","), progress=False)
    prof.disable()
    wall = time.perf_counter() - t
    st = pstats.Stats(prof)
    trace, n_trace = cumulative(st, "jax/_src/pjit.py", "_trace_for_jit")
    comp, n_comp = cumulative(st, "jax/_src/compiler.py", "backend_compile_and_load")
    print(f"- machine: {describe()}; jax {jax.__version__}; {date.today()}")
    print(f"- command: python benchmarks/trace_share.py --dampers {args.dampers} --stages {args.stages}")
    print(f"| identify wall | tracing (_trace_for_jit, {n_trace} calls) | XLA compile ({n_comp} programs) | rest |")
    print("|---|---|---|---|")
    print(f"| {wall:.1f} s | {trace:.1f} s ({100 * trace / wall:.0f} %) | {comp:.1f} s ({100 * comp / wall:.0f} %) | "
          f"{wall - trace - comp:.1f} s |")
    if args.by_function:
        print("\n| JAX event | function | seconds | calls |")
        print("|---|---|---|---|")
        for (event, fn), (sec, n) in sorted(events.items(), key=lambda kv: -kv[1][0])[:15]:
            print(f"| {event} | `{fn}` | {sec:.2f} | {n} |")


if __name__ == "__main__":
    main()
