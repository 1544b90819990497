"""The batched fits in chunks: one call over every member against two members per call, two calls at once.

Run by hand, nothing else running (the ratios need the machine's cores to themselves):
    python benchmarks/chunked_fit.py [--iterations 10]

The diagnosis's screening fit of the bundled campaign (every catalogue candidate and the baseline,
13 members, from the catalogue's starts; the damper sets identified from the campaign by the fit
stages).  Each mode is run once for one iteration (compiling its programs), then timed over
``--iterations`` iterations:

* ``whole batch``: one compiled call over all 13 members per iteration (every member stepped,
  finished or not) - the loop before chunks;
* ``chunks of 2, one at a time``: the unfinished members only, two per call, in sequence;
* ``chunks of 2, 2 workers``: the same calls, two at once in threads (the default).

Also times one chunk's step alone and two of them at once.  Prints a markdown table.
"""
import argparse
import platform
import threading
import time

import numpy as np

import lsdjax  # noqa: F401  (float64)
from lsdjax._cli import default_data_path, enable_compilation_cache
from lsdjax.catalogue import CATALOGUE
from lsdjax.data import load_dataset
from lsdjax.diagnose import _problem as P
from lsdjax.diagnose import _select as S
from lsdjax.diagnose._run import baseline_sets
from lsdjax.params import DamperParams, default_config_path, load_parameter_set


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=10)
    args = ap.parse_args()
    enable_compilation_cache()
    ds = load_dataset(default_data_path())
    base = load_parameter_set(default_config_path()).parameters("mean")
    legs = sorted({d for t in ds.drops() for d in t.stroke_m})
    sets = baseline_sets(ds, legs, base)
    records = P.drop_records(ds, legs)
    effects = [e for e in CATALOGUE if not CATALOGUE[e].extends]
    layout = P.Layout.of(effects)
    width = 1 + max(len(CATALOGUE[e].fit) for e in effects)
    members = [()] + [(e,) for e in effects]
    data = P.make_data(records, {d: base.replace(damper=DamperParams(**sets[d])) for d in legs})
    modes = [("whole batch (13 per call)", None, 1), ("chunks of 2, one at a time", 2, 1), ("chunks of 2, 2 workers", 2, 2)]
    rows, chi2 = [], {}
    for label, chunk, workers in modes:
        t = time.perf_counter()
        S.fit_members(layout, members, data, width=width, max_iterations=1, tol=S.RANK_TOL, chunk=chunk, workers=workers)
        t_first = time.perf_counter() - t
        stamps = []
        t = time.perf_counter()
        fits = S.fit_members(layout, members, data, width=width, max_iterations=args.iterations, tol=S.RANK_TOL, chunk=chunk,
                             workers=workers, progress=lambda i, c: stamps.append(time.perf_counter()))
        wall = time.perf_counter() - t
        chi2[label] = np.array([f.chi2 for f in fits])
        rows.append((label, t_first, wall, fits[0].iterations))
        print(f"{label}: first call (compiles) {t_first:.1f} s, fit {wall:.1f} s", flush=True)
    # one chunk's fit step alone, and two at once
    sub = members[:2]
    one = lambda: S.fit_members(layout, sub, data, width=width, max_iterations=1, tol=S.RANK_TOL, chunk=None, workers=1)
    one()
    t = time.perf_counter()
    one()
    alone = time.perf_counter() - t
    th = [threading.Thread(target=one) for _ in range(2)]
    t = time.perf_counter()
    [x.start() for x in th]
    [x.join() for x in th]
    both = time.perf_counter() - t
    ref = rows[0][2]
    print(f"\nmachine: {platform.processor() or platform.machine()}, {__import__('os').cpu_count()} cores; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}\n")
    print("| mode | first call, compiling (s) | fit (s) | iterations | fit time / whole batch's |")
    print("|---|---|---|---|---|")
    for label, t_first, wall, its in rows:
        print(f"| {label} | {t_first:.1f} | {wall:.1f} | {its} | {wall / ref:.2f} |")
    diff = max(float(np.max(np.abs(chi2[k] - chi2[modes[0][0]]) / chi2[modes[0][0]])) for k in chi2)
    print(f"\nlargest relative difference of a member's chi-square between the modes: {diff:.1e}")
    print(f"one 2-member call (starting cost and one step) alone {alone:.2f} s; two at once {both:.2f} s: "
          f"{2 * alone / both:.2f}x the work per second")


if __name__ == "__main__":
    main()
