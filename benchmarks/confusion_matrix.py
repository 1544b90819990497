"""Confusion matrix of ``lsdjax.diagnose``: conceal each effect in a synthetic campaign, diagnose it, tabulate.

    python benchmarks/confusion_matrix.py --truths none,body_flexibility,... --effects ... --seeds 11,12 [--out DIR]
        [--baseline params.toml]

For every (true effect, seed) a campaign is made with ``lsdjax.synth`` (amplitude drawn from the
catalogue's concealment range with that seed; "none" conceals nothing, "a+b" two effects), then diagnosed with the
candidate set ``--effects``.  Prints a markdown confusion matrix (rows: concealed, columns: found)
and each run's finding, criterion, time and the concealed effect's signal chi-square
(``benchmarks/effect_signal.py``: below the threshold, "none" is the right answer); writes ``results.json`` to ``--out`` (rerunning
skips the finished runs).  ``--baseline`` passes damper sets fitted once (e.g. a diagnosis's
``baseline_params.toml``; every synthetic campaign records the same four dampers) instead of
identifying them again in every run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--truths", required=True)
    ap.add_argument("--effects", default="all")
    ap.add_argument("--seeds", default="11")
    ap.add_argument("--out", default="out/confusion")
    ap.add_argument("--baseline", default=None)
    args = ap.parse_args(argv)
    from lsdjax.catalogue import parse_effects
    from lsdjax.diagnose.__main__ import main as diagnose
    from lsdjax.synth import make_campaign, parse_conceal

    sys.path.insert(0, str(Path(__file__).parent))
    from effect_signal import signal_chi2

    truths = [t.strip() for t in args.truths.split(",")]
    effects = parse_effects(args.effects)
    seeds = [int(s) for s in args.seeds.split(",")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else []
    done = {(r["truth"], r["seed"], tuple(r["effects"])) for r in results}
    for truth in truths:
        for seed in seeds:
            if (truth, seed, tuple(effects)) in done:
                continue
            camp = out / f"{truth}-{seed}" / "campaign"
            camp.parent.mkdir(parents=True, exist_ok=True)
            conceal = None if truth == "none" else parse_conceal(truth.replace("+", ","), seed)  # "a+b": two effects
            make_campaign(camp, seed=seed, conceal=conceal, overwrite=True)
            t = time.perf_counter()
            argv = ["--data", str(camp), "--out", str(camp.parent / "diagnosis"), "--effects", ",".join(effects)]
            rc = diagnose(argv + (["--baseline", args.baseline] if args.baseline else []))
            wall = time.perf_counter() - t
            doc = tomllib.loads((camp.parent / "diagnosis" / "diagnosis.toml").read_text()) if rc == 0 else {}
            signal = signal_chi2(camp)[1] if conceal else 0.0  # what the best fit of the truth could gain at most
            rank = doc.get("ranking", [])
            results.append({"truth": truth, "seed": seed, "effects": effects, "finding": doc.get("finding", f"error rc={rc}"),
                            "concealed": conceal, "wall_s": wall, "signal_chi2": signal,
                            "best_delta_bic": rank[1]["delta_bic"] if len(rank) > 1 else None,
                            "best_label": rank[1]["label"] if len(rank) > 1 else None,
                            "heldout": {k: v for k, v in (rank[1] if len(rank) > 1 else {}).items() if k.startswith("heldout")}})
            results_path.write_text(json.dumps(results, indent=1))
            print(f"{truth} seed {seed}: found {results[-1]['finding']} ({wall:.0f} s; signal chi-square {signal:.1f})", flush=True)
    print("\n| concealed | seed | found | best single candidate, delta BIC | signal | recovered (truth) | wall s |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        print(run_row(out, r))
    cols = ["none"] + effects + sorted({r["finding"] for r in results if "+" in r["finding"]})
    rows = [t for t in dict.fromkeys(r["truth"] for r in results)]
    print("\n| concealed \\ found | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    for t in rows:
        rs = [r for r in results if r["truth"] == t]
        print(f"| {t} | " + " | ".join(str(sum(r["finding"] == c for r in rs)) for c in cols) + " |")
    return 0


def run_row(out: Path, r: dict) -> str:
    """One run as a markdown row: the finding, the best single candidate's criterion, the concealed
    signal, and each concealed parameter the finding fitted as value ± standard error (truth), read
    from the run's ``diagnosis.toml``."""
    path = out / f"{r['truth']}-{r['seed']}" / "diagnosis" / "diagnosis.toml"
    model = tomllib.loads(path.read_text()).get("model", {}) if path.exists() else {}
    vals, se = model.get("parameters", {}), model.get("std_error", {})
    rec = []
    for name, params in (r.get("concealed") or {}).items():
        for p, truth in params.items():
            key = f"{name}.{p}"
            if key in vals:
                rec.append(f"{key} {vals[key]:.5g} ± {se.get(key, float('nan')):.2g} ({truth:.5g})")
    best = f"{r['best_label']} {r['best_delta_bic']:.0f}" if r.get("best_label") else "-"
    signal = f"{r['signal_chi2']:.3g}" if r.get("concealed") else "-"
    return (f"| {r['truth']} | {r['seed']} | {r['finding']} | {best} | {signal} | {'; '.join(rec) or '-'} | "
            f"{r['wall_s']:.0f} |")


if __name__ == "__main__":
    sys.exit(main())
