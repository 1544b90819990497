"""The held-out fits in the screen's whole layout or in the layout cut to their members, side by side.

Run by hand, nothing else running:
    python benchmarks/heldout_layout.py --diagnosis DIR [--order whole,cut,cut,whole] [--max-iterations 10]

``DIR``: a finished ``lsdjax.diagnose`` output folder (its ``diagnosis.toml`` names the campaign, the
candidates tested and the ranking; its ``baseline_params.toml`` the damper sets).  The members are the
diagnosis's held-out ones: the baseline and the best candidates with a held-out gain, started from their
screening values.  Each run of ``--order`` fits them on each drop condition and predicts the other
(``lsdjax.diagnose._select.heldout_chi2``) in one of two layouts:

* ``whole``: the screen's layout (every candidate tested) at the screen's width, as before the
  twenty-third session;
* ``cut``: ``Layout.restricted`` to the members, at the width they need (``Layout.width_of``).

Every run starts with JAX's in-memory caches cleared and no persistent caches (``LSDJAX_PROGRAM_CACHE=off``,
no compilation cache), so each traces and compiles its programs as a new campaign's diagnosis does.  The
quasi-static carries are left out (the members here free none).  Prints a markdown table: seconds per run, the
held-out gains of each member in each layout, and their largest difference.  Synthetic data only.
"""
import argparse
import os
import time
import tomllib
from pathlib import Path

os.environ.setdefault("LSDJAX_PROGRAM_CACHE", "off")

import jax
import numpy as np

import lsdjax  # noqa: F401  (float64)
from lsdjax.catalogue import CATALOGUE
from lsdjax.data import load_dataset
from lsdjax.diagnose import _problem as P
from lsdjax.diagnose import _select as S
from lsdjax.params import DamperParams, IDENTIFIED, default_config_path, load_parameter_set

from _machine import describe


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--diagnosis", required=True, help="a finished lsdjax.diagnose output folder")
    ap.add_argument("--order", default="whole,cut,cut,whole")
    ap.add_argument("--max-iterations", type=int, default=10)
    a = ap.parse_args()
    folder = Path(a.diagnosis)
    doc = tomllib.loads((folder / "diagnosis.toml").read_text())
    ds = load_dataset(doc["dataset"])
    given = load_parameter_set(folder / "baseline_params.toml")
    base = load_parameter_set(default_config_path()).parameters("mean")
    legs = sorted({d for t in ds.drops() for d in t.stroke_m})
    params = {d: base.replace(damper=DamperParams(**{k: float(getattr(given.dampers[d], k)) for k in IDENTIFIED})) for d in legs}
    records = P.drop_records(ds, legs)
    effects = list(doc["effects_tested"])
    whole = P.Layout.of(effects)
    width = whole.width_of([(e,) for e in effects if not CATALOGUE[e].extends])
    rows = [r for r in doc["ranking"] if r["label"] == "baseline" or "heldout_gain_c1_to_c2" in r]
    members = [() if r["label"] == "baseline" else tuple(r["label"].split("+")) for r in rows]
    starts = [dict(r["parameters"]) for r in rows]
    cut = whole.restricted(members)
    layouts = {"whole": (whole, width), "cut": (cut, cut.width_of(members))}
    print(f"members: {[r['label'] for r in rows]}; whole: {len(whole.candidates)} candidates, width {width}; "
          f"cut: {cut.candidates}, width {layouts['cut'][1]}", flush=True)
    times, gains = [], {}
    for label in a.order.split(","):
        layout, w = layouts[label]
        jax.clear_caches()
        t = time.perf_counter()
        chi2 = S.heldout_chi2(layout, members, records, params, w, starts=starts, max_iterations=a.max_iterations)
        dt = time.perf_counter() - t
        g, _ = S.heldout_gains(chi2)
        gains.setdefault(label, g)
        times.append((label, dt))
        print(f"{label}: {dt:.1f} s; gains " + ", ".join(f"{k} {np.round(v, 5).tolist()}" for k, v in g.items()), flush=True)
    print(f"\n- machine: {describe()}; jax {jax.__version__}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"- command: `python benchmarks/heldout_layout.py --diagnosis {a.diagnosis} --order {a.order} "
          f"--max-iterations {a.max_iterations}`\n")
    print("| run | layout | seconds |")
    print("|---|---|---|")
    for i, (label, dt) in enumerate(times, 1):
        print(f"| {i} | {label} | {dt:.1f} |")
    mean = {k: np.mean([dt for lab, dt in times if lab == k]) for k in layouts if any(lab == k for lab, _ in times)}
    if len(mean) == 2:
        print(f"\nmean cut / whole: {mean['cut'] / mean['whole']:.2f}")
        diff = max(float(np.max(np.abs(gains["cut"][k] - gains["whole"][k]))) for k in gains["whole"])
        print(f"largest difference of a held-out gain between the layouts: {diff:.2e}")


if __name__ == "__main__":
    main()
