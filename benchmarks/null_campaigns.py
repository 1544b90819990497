"""False findings on null campaigns: no missing physics, only sensor errors or a model-form difference.

Each campaign is the paper's model (configs/paper.toml, the four dampers) with one kind of
imperfection that is *not* physics; ``lsdjax.diagnose`` (all catalogue effects, learned stage
on "auto") must answer ``finding = "none"`` with no significant unexplained structure.  Kinds:

* ``white``      - white noise only (the project's own kind of campaign);
* ``coloured``   - drift (AR(1)), 50 Hz hum with harmonics and pink noise on the drop channels;
* ``offsets``    - zero offsets on every drop series and 1 % force gains (quasi-static tests clean);
* ``smoothing``  - the truth simulated with every smoothing width x10 (a model-form difference);
* ``sharp``      - the drops simulated by ``benchmarks/sharp_reference.py`` (scipy RK45 with
  event restarts, sharp switches): an independent implementation of the same equations.

Usage (each diagnosis takes minutes; results are appended to ``OUT/results.jsonl`` and a
finished (kind, seed) is skipped when the command is run again)::

    python benchmarks/null_campaigns.py --out /tmp/null --kinds sharp,coloured,offsets --seeds 1,2

Prints a markdown table (kind, seed, finding, unexplained, chi2/N baseline and best, wall time,
peak RSS, offset/gain coverage against truth.toml).  Synthetic data only.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OFFSETS = ["--offsets", "random:qs_stroke_m=0,qs_force_N=0"]  # every drop series, the quasi-static tests clean
GAINS = ["--gains", "random:qs_force_N=0"]  # 1 % on the drop force transducers
SYNTH = {
    "white": [],
    "coloured": ["--drift", "stroke_m=2e-5@0.2,force_N=5@0.1,accel_m_s2=0.2@0.1",
                 "--hum", "50:force_N=8,accel_m_s2=0.3,stroke_m=1e-5:harmonics=0.3,0.1", "--pink", "force_N=3"],
    "offsets": OFFSETS + GAINS,
    "smoothing": ["--model-form", "smoothing=10"],
}


def make(kind: str, seed: int, out: Path) -> None:
    """Write the campaign of ``kind`` and ``seed`` into ``out`` (replacing an earlier synthetic one).

    ``conceal-NAME`` (not a null campaign): the catalogue effect NAME concealed at a strength drawn
    with the seed, under the coloured noise *and* the offsets and gains of the null kinds."""
    if kind.startswith("conceal-"):
        cmd = [sys.executable, "-m", "lsdjax.synth", "--out", str(out), "--seed", str(seed), "--overwrite",
               "--conceal", kind.removeprefix("conceal-"), *SYNTH["coloured"], *SYNTH["offsets"]]
        subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True, text=True)
        return
    if kind in SYNTH:
        cmd = [sys.executable, "-m", "lsdjax.synth", "--out", str(out), "--seed", str(seed), "--overwrite", *SYNTH[kind]]
        subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True, text=True)
        return
    if kind != "sharp":
        raise SystemExit(f"unknown kind {kind!r}: choose from {', '.join([*SYNTH, 'sharp'])}")
    sys.path.insert(0, str(HERE))
    import dataclasses

    import sharp_reference as S
    from lsdjax import synth
    from lsdjax.data import DropTest, write_dataset
    from lsdjax.params import default_config_path, load_parameter_set

    pset = load_parameter_set(default_config_path())
    legs = sorted(pset.dampers)
    tests, _ = synth.simulate_campaign(pset, legs)
    out_tests = []
    for t in tests:
        if isinstance(t, DropTest):
            runs = {n: S.drop_sharp(pset.parameters(n), t.drop_height_m, t.time_s, rtol=1e-8, atol=1e-10) for n in legs}
            t = dataclasses.replace(t, stroke_m={n: r["stroke_m"] for n, r in runs.items()},
                                    main_force_N={n: r["main_force_N"] for n, r in runs.items()},
                                    aux_force_N={n: r["aux_force_N"] for n, r in runs.items()},
                                    accel_m_s2=np.mean([r["accel_m_s2"] for r in runs.values()], axis=0))
        out_tests.append(t)
    noise = dict(synth.DEFAULT_NOISE)
    noisy = synth.add_noise(out_tests, noise, seed)
    truth = synth.truth_document(pset, legs, noise, seed, (1, 2), [], "paper.toml")
    truth["model_form"] = {"note": "drops simulated by benchmarks/sharp_reference.py (scipy RK45, event restarts, sharp "
                                   "switches, rtol 1e-8); quasi-static tests by lsdjax"}
    desc = ("SYNTHETIC null campaign: the paper's model, drops from an independent sharp-switch implementation "
            f"(benchmarks/sharp_reference.py), white noise {noise}, seed {seed}. Not a measurement.")
    write_dataset(out, "lsdjax-null-sharp", desc, noisy, synthetic=True, overwrite=True, truth=truth)


def slow_means(kind: str, seed: int, data: Path, root: Path) -> dict:
    """``{test: {series: mean}}`` of the drift, hum and pink noise over each record of a ``conceal-`` campaign:
    its measured series less those of the same campaign made with the offsets and gains only (the same seed
    draws the same white noise).  Drift slower than the record is an offset to the data (docs/noise.md), so
    a record's zero is the applied offset plus this mean."""
    from lsdjax.synth import series_mean_differences

    twin = root / f"{kind}-s{seed}-twin"
    if not (twin / "manifest.toml").exists():  # deterministic in the seed: made once
        cmd = [sys.executable, "-m", "lsdjax.synth", "--out", str(twin), "--seed", str(seed), "--overwrite",
               "--conceal", kind.removeprefix("conceal-"), *SYNTH["offsets"]]
        subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True, text=True)
    return series_mean_differences(data, twin)


def coverage(diag: dict, truth: dict, slow: dict | None = None) -> dict:
    """Fraction of the true offsets and gains (truth.toml [sensors]) within 2 SE of the diagnosis's estimates.

    With ``slow`` (:func:`slow_means`), an offset is compared with the record's zero: the applied offset
    plus the record's mean of drift, hum and pink noise."""
    sens = truth.get("sensors", {})
    out = {}
    rows = diag.get("nuisances", {}).get("model") or diag.get("nuisances", {}).get("baseline") or []
    col = {"stroke_m": "stroke_m_{}", "main_force_N": "main_force_N_{}", "aux_force_N": "aux_force_N_{}", "accel_m_s2": "accel_m_s2"}
    for kind, key, se_key in (("offsets", "offset", "offset_se"), ("gains", "gain", "gain_se")):
        applied = sens.get(kind, {}).get("applied", {})
        if not applied:
            continue
        hits = total = 0
        for r in rows:
            if key not in r:
                continue
            name = col[r["channel"]].format(r["leg"])
            tests = [r["test"]] if r["test"] != "all" else [t for t in applied if t.startswith("drop")]
            for tid in tests:
                true = applied.get(tid, {}).get(name)
                if true is None:
                    continue
                if slow is not None and kind == "offsets":
                    true += slow[tid][name]
                total += 1
                hits += abs(r[key] - true) < 2 * r[se_key]
        out[kind] = (hits, total)
    return out


def run(kind: str, seed: int, root: Path, extra=()) -> dict:
    data = root / f"{kind}-s{seed}"
    t0 = time.perf_counter()
    if not (data / "manifest.toml").exists() or not (root / f"{kind}-s{seed}-diag" / ".checkpoints").exists():
        make(kind, seed, data)
    t_make = time.perf_counter() - t0
    out = root / f"{kind}-s{seed}-diag"
    # an earlier run of this campaign that stopped part way continues from its checkpoints
    again = "--resume" if (out / ".checkpoints").exists() else "--fresh"
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "lsdjax.diagnose", "--data", str(data), "--out", str(out), again, *extra]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr)
    row = {"kind": kind, "seed": seed, "returncode": p.returncode, "wall_s": wall, "make_s": t_make,
           "peak_rss_gb": int(rss.group(1)) / 1e6 if rss else None}
    if p.returncode != 0:
        row["error"] = p.stderr[-2000:]
        return row
    diag = tomllib.loads((out / "diagnosis.toml").read_text())
    truth = tomllib.loads((data / "truth.toml").read_text())
    chi = {r["label"]: r["chi2_per_sample"] for r in diag["ranking"]}
    u = diag.get("unexplained")
    row.update(finding=diag["finding"], unexplained=None if u is None else bool(u["significant"]),
               beyond=None if u is None else {"place": u.get("place"), "terms": u.get("terms"), "heldout": u.get("heldout"),
                                               "before": u.get("chi2_per_sample_before"), "after": u.get("chi2_per_sample_after"),
                                               "stage_s": diag.get("timings_s", {}).get("beyond the catalogue")},
               chi2_baseline=chi.get("baseline"), chi2_best=min(chi.values()), coverage=coverage(diag, truth),
               gains=[(r["channel"], r["leg"], r["gain"], r["gain_se"]) for r in diag["nuisances"].get("baseline", []) if "gain" in r],
               timings=diag.get("timings_s", {}))
    if kind.startswith("conceal-"):
        # named right, and each concealed parameter's z-score against the diagnosis's standard error
        true = {f"{e['name']}.{k}": v for e in truth.get("effects", []) for k, v in e.get("parameters", {}).items()}
        model = diag.get("model", {})
        z = {k: (model["parameters"][k] - true[k]) / model["std_error"][k] for k in model.get("parameters", {})
             if k in true and model["std_error"].get(k, 0) > 0}
        row.update(expected=kind.removeprefix("conceal-"), z=z,
                   coverage_zero=coverage(diag, truth, slow_means(kind, seed, data, root)))
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--kinds", default="sharp,coloured,offsets,white,smoothing")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--table", action="store_true", help="print the table of the campaigns already in --out, run nothing")
    ap.add_argument("--effects", default="all", help="the catalogue candidates the diagnoses test (--effects of lsdjax.diagnose)")
    ap.add_argument("--learn", default="auto", help="--learn of lsdjax.diagnose: always runs the stage beyond the catalogue")
    args = ap.parse_args(argv)
    root = Path(args.out)
    root.mkdir(parents=True, exist_ok=True)
    results = root / "results.jsonl"
    done = ({(r["kind"], r["seed"]) for r in map(json.loads, results.read_text().splitlines()) if "error" not in r}
            if results.exists() else set())
    for seed in [] if args.table else [int(s) for s in args.seeds.split(",")]:
        for kind in args.kinds.split(","):
            if (kind, seed) in done:
                continue
            row = run(kind, seed, root, ["--effects", args.effects, "--learn", args.learn])
            with open(results, "a") as f:
                f.write(json.dumps(row) + "\n")
            print(json.dumps({k: row.get(k) for k in ("kind", "seed", "finding", "unexplained", "beyond", "chi2_baseline", "chi2_best",
                                                       "wall_s", "peak_rss_gb", "coverage")}), flush=True)
    rows = list({(r["kind"], r["seed"]): r for r in map(json.loads, results.read_text().splitlines())}.values())  # the latest per campaign
    print("\n| kind | seed | finding | unexplained significant | chi2/N baseline | chi2/N best | wall s | peak RSS GB | offsets in 2 SE | gains in 2 SE |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        cov = r.get("coverage") or {}
        f = lambda k: f"{cov[k][0]}/{cov[k][1]}" if k in cov else "-"  # noqa: E731
        print(f"| {r['kind']} | {r['seed']} | {r.get('finding', 'ERROR')} | {'not run' if r.get('unexplained') is None and 'finding' in r else r.get('unexplained')} | {r.get('chi2_baseline') or 0:.3f} "
              f"| {r.get('chi2_best') or 0:.3f} | {r['wall_s']:.0f} | {r.get('peak_rss_gb') or 0:.2f} | {f('offsets')} | {f('gains')} |")
    nulls = [r for r in rows if "expected" not in r]
    false = [r for r in nulls if r.get("finding") not in (None, "none") or r.get("unexplained")]
    print(f"\nfalse findings: {len(false)} of {len(nulls)} null campaigns")
    for r in rows:
        if "expected" in r:
            zs = ", ".join(f"{k} {v:+.1f}" for k, v in r.get("z", {}).items())
            cz = r.get("coverage_zero")
            if cz is None and "finding" in r:  # a row of an earlier version of this script
                data = root / f"{r['kind']}-s{r['seed']}"
                diag = tomllib.loads((root / f"{r['kind']}-s{r['seed']}-diag" / "diagnosis.toml").read_text())
                cz = coverage(diag, tomllib.loads((data / "truth.toml").read_text()), slow_means(r["kind"], r["seed"], data, root))
            words = "; ".join(f"{k} {h}/{t} within 2 SE of the record's zero" if k == "offsets" else f"{k} {h}/{t} within 2 SE"
                              for k, (h, t) in (cz or {}).items())
            print(f"concealed {r['expected']} (seed {r['seed']}): answered {r.get('finding')}; z-scores {zs or '-'}; {words or '-'}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("LSDJAX_JAX_CACHE", str(Path.home() / ".cache" / "lsdjax" / "jax"))
    sys.exit(main())
