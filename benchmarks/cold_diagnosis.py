"""A new campaign's diagnosis with empty caches: where its time goes, stage by stage.

Run by hand, alone on the machine.  Makes (or reuses) the issue-15 campaign (seed 11, air
release concealed, drift, hum, pink noise, offsets and gains; synthetic), points JAX's
compilation cache and lsdjax's program cache at empty folders, and runs one
``lsdjax.diagnose(campaign, effects="all", learn="always")``.  JAX's own timings
(``jax.monitoring`` events: tracing, lowering to StableHLO, XLA compilation) are summed per
stage of the diagnosis and per traced function, so the stage table says how much of each
stage was spent making programs and how much running them.

    python benchmarks/cold_diagnosis.py --out /tmp/cold [--learn always] [--effects all] [--warm]

``--campaign DIR --baseline PARAMS --max-iterations 6 --effects a,b --learn auto``: another campaign
(e.g. the bundled one, as the suite's diagnosis test runs it), from given damper sets.

``--warm``: keep the caches of an earlier run in ``--out`` (a warm diagnosis, for comparison).
"""

import argparse
import collections
import os
import resource
import shutil
import subprocess
import sys
import threading
import time
from datetime import date
from pathlib import Path

from _machine import describe

ROOT = Path(__file__).resolve().parents[1]
SENSORS = ["--drift", "stroke_m=2e-5@0.2,force_N=5@0.1,accel_m_s2=0.2@0.1",
           "--hum", "50:force_N=8,accel_m_s2=0.3,stroke_m=1e-5:harmonics=0.3,0.1", "--pink", "force_N=3",
           "--offsets", "random:qs_stroke_m=0,qs_force_N=0", "--gains", "random:qs_force_N=0"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--conceal", default="air_release")
    ap.add_argument("--effects", default="all")
    ap.add_argument("--learn", default="always")
    ap.add_argument("--warm", action="store_true")
    ap.add_argument("--campaign", type=Path, help="a campaign folder to diagnose instead of making one")
    ap.add_argument("--baseline", type=Path, help="damper sets to start from (a params TOML of lsdjax.fit)")
    ap.add_argument("--max-iterations", type=int, default=10)
    ap.add_argument("--arenas", type=int, default=2, help="glibc malloc arenas (MALLOC_ARENA_MAX; 0: glibc's default), "
                    "as a python -m lsdjax command caps them before JAX starts a thread (lsdjax._heap)")
    args = ap.parse_args()
    if args.arenas > 0 and os.environ.get("MALLOC_ARENA_MAX") != str(args.arenas):
        # glibc fixes its arena limit when a second thread first allocates: set it before this process starts
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, "MALLOC_ARENA_MAX": str(args.arenas)})
    args.out.mkdir(parents=True, exist_ok=True)
    campaign = args.campaign or args.out / "campaign"
    if not (campaign / "manifest.toml").exists():
        subprocess.run([sys.executable, "-m", "lsdjax.synth", "--out", str(campaign), "--seed", str(args.seed),
                        "--conceal", args.conceal, *SENSORS], check=True, cwd=ROOT)
    cache = args.out / "cache"
    if not args.warm:
        for p in (cache, Path(str(cache) + "-programs"), args.out / "diagnosis"):
            shutil.rmtree(p, ignore_errors=True)
    cache.mkdir(exist_ok=True)
    os.environ["LSDJAX_JAX_CACHE"] = str(cache)
    os.environ.setdefault("EQX_ON_ERROR", "nan")  # as the command line: the compiled solves can be kept on disk

    import jax

    import lsdjax as L
    from lsdjax._cli import enable_compilation_cache

    stage = ["setup"]
    spans, peak, began = {}, collections.defaultdict(float), [time.perf_counter()]
    by_stage = collections.defaultdict(lambda: collections.Counter())
    by_function = collections.defaultdict(lambda: [0.0, 0])

    def listen(event, seconds, **kw):
        if event.startswith("/jax/core/compile/"):
            kind = event.rsplit("/", 1)[1].replace("_duration", "")
            by_stage[stage[0]][kind] += seconds
            row = by_function[(kind, kw.get("fun_name", "?"))]
            row[0] += seconds
            row[1] += 1

    class Progress:
        def __init__(self):
            self.t0 = time.perf_counter()

        def __call__(self, name, iteration, cost):
            pass

        def message(self, text):
            if text.endswith(": running"):
                now = time.perf_counter()
                spans[stage[0]] = spans.get(stage[0], 0.0) + now - began[0]
                stage[0], began[0] = text.removesuffix(": running"), now
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {text}", flush=True)

    def sample_rss():  # the resident set every 0.2 s, its maximum per stage
        while not done.is_set():
            with open("/proc/self/status") as f:
                rss = next(float(line.split()[1]) / 1e6 for line in f if line.startswith("VmRSS:"))
            peak[stage[0]] = max(peak[stage[0]], rss)
            done.wait(0.2)

    done = threading.Event()
    threading.Thread(target=sample_rss, daemon=True).start()
    jax.monitoring.register_event_duration_secs_listener(listen)
    enable_compilation_cache()
    t = time.perf_counter()
    d = L.diagnose(campaign, effects=args.effects, learn=args.learn, progress=Progress(), baseline=args.baseline,
                   max_iterations=args.max_iterations,
                   checkpoint_dir=args.out / "diagnosis" / "checkpoints")
    wall = time.perf_counter() - t
    spans[stage[0]] = spans.get(stage[0], 0.0) + time.perf_counter() - began[0]
    done.set()
    d.save(args.out / "diagnosis")
    rss_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    print(f"\n- machine: {describe()}; jax {jax.__version__}; {date.today()}")
    print(f"- command: python benchmarks/cold_diagnosis.py --out DIR --seed {args.seed} --conceal {args.conceal} "
          f"--effects {args.effects} --learn {args.learn} --max-iterations {args.max_iterations}"
          f"{f' --campaign {args.campaign} --baseline {args.baseline}' if args.campaign else ''}{' --warm' if args.warm else ''}")
    print(f"- answer: {d.finding}; wall {wall:.1f} s; peak RSS {rss_gb:.2f} GB; MALLOC_ARENA_MAX {os.environ.get('MALLOC_ARENA_MAX', 'unset')}")
    print("\n| stage (checkpoint name) | wall s | tracing s | lowering s | XLA compile s | peak RSS GB |")
    print("|---|---|---|---|---|---|")
    tot = collections.Counter()
    for name, c in by_stage.items():
        tot.update(c)
        print(f"| {name} | {spans.get(name, 0.0):.1f} | {c['jaxpr_trace']:.1f} | {c['jaxpr_to_mlir_module']:.1f} | "
              f"{c['backend_compile']:.1f} | {peak.get(name, 0.0):.2f} |")
    print(f"| all | {wall:.1f} | {tot['jaxpr_trace']:.1f} | {tot['jaxpr_to_mlir_module']:.1f} | {tot['backend_compile']:.1f} | "
          f"{max(peak.values(), default=0.0):.2f} |")
    print("\n| the loop's timings | s |")
    print("|---|---|")
    for k, v in d.timings.items():
        print(f"| {k} | {v:.1f} |")
    print("\n| JAX event | function | seconds | calls |")
    print("|---|---|---|---|")
    for (event, fn), (sec, n) in sorted(by_function.items(), key=lambda kv: -kv[1][0])[:25]:
        print(f"| {event} | `{fn}` | {sec:.2f} | {n} |")


if __name__ == "__main__":
    main()
