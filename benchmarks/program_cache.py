"""A warm process with and without the program cache (lsdjax.programs), side by side.

Run by hand.  Each measurement is a fresh Python process (what a command line, a notebook kernel or
a test's subprocess is), with JAX's persistent compilation cache already filled, so what differs is
whether the traced programs are loaded from disk (``on``) or traced again (``off``,
``LSDJAX_PROGRAM_CACHE=off``).  The first, unreported run fills both caches; then ``off`` and ``on``
alternate ``--repeats`` times, so a drift of the machine's speed falls on both.

    python benchmarks/program_cache.py [--job fit|diagnose] [--repeats 2]

``fit``: ``lsdjax.identify`` of the bundled campaign, all dampers, quasi-static and drop stages.
``diagnose``: ``lsdjax.diagnose`` of the bundled campaign with two candidates and no learned stage.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

from _machine import describe

ROOT = Path(__file__).resolve().parents[1]

JOBS = {
    "fit": "import lsdjax as L; L.enable_compilation_cache(); "
           "L.identify({data!r}, dampers='all', stages=['qs', 'drop'], progress=False)",
    "diagnose": "import lsdjax as L; L.enable_compilation_cache(); "
                "L.diagnose({data!r}, effects=['body_flexibility', 'compliant_ground'], learn='never', "
                "checkpoint_dir={out!r}, progress=False)",
}


def run(job: str, mode: str, cache: str) -> float:
    env = dict(os.environ, EQX_ON_ERROR="nan", LSDJAX_JAX_CACHE=cache)
    env["LSDJAX_PROGRAM_CACHE"] = "off" if mode == "off" else cache + "-programs"
    with tempfile.TemporaryDirectory() as out:
        code = JOBS[job].format(data=str(ROOT / "data" / "synthetic-campaign"), out=out)
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True)
        return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--job", choices=sorted(JOBS), default="fit")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cache = str(Path(tmp) / "jax")
        fill = run(args.job, "on", cache)
        rows = {"off": [], "on": []}
        for _ in range(args.repeats):
            for mode in ("off", "on"):
                rows[mode].append(run(args.job, mode, cache))
    off, on = min(rows["off"]), min(rows["on"])
    print(f"- machine: {describe()}; {date.today()}")
    print(f"- command: python benchmarks/program_cache.py --job {args.job} --repeats {args.repeats}")
    print(f"- cold (both caches empty, the filling run): {fill:.1f} s")
    print("| process | runs (s) | best (s) |")
    print("|---|---|---|")
    print(f"| warm compilation cache, programs traced (`LSDJAX_PROGRAM_CACHE=off`) | "
          f"{', '.join(f'{x:.1f}' for x in rows['off'])} | {off:.1f} |")
    print(f"| warm compilation cache, programs loaded | {', '.join(f'{x:.1f}' for x in rows['on'])} | {on:.1f} |")
    print(f"- ratio traced / loaded (best of each): {off / on:.2f}")


if __name__ == "__main__":
    main()
