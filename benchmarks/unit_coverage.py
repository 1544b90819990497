"""Coverage of a found effect's standard errors under slow drift: the per-unit scale factor (docs/noise.md).

Each case is a synthetic campaign with one catalogue effect concealed (``lsdjax.synth --conceal``) under
one kind of sensor error; the diagnosis screens that effect alone (``--effects NAME``, ``learn="never"``)
and its parameters are compared with truth.toml.  Kinds: ``white`` (white noise only), ``drift``
(stroke 2e-5 m at 0.2 s, forces 5 N at 0.1 s, acceleration 0.2 m/s^2 at 0.1 s), ``coloured`` (drift, hum
and pink noise), ``all`` (coloured plus offsets and 1 % force gains: ``null_campaigns.py``'s
``conceal-NAME``).  A case is ``KIND:SEED:EFFECT``; ``--baseline`` gives every case these damper sets
(else each diagnosis identifies its own).

Each diagnosis checkpoints into ``OUT/KIND-SEED-EFFECT/checkpoints`` and resumes from it: a checkpoint
folder an earlier diagnosis of the same campaign left (copied there) reruns only the stages after what
it holds.  Prints, per parameter: the estimate, its error, the truth, z, and the scale factor with its
units (the report's note).

    python benchmarks/unit_coverage.py --out /tmp/units --cases drift:11:air_release,white:11:air_release \
        [--baseline B.toml]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DRIFT = ["--drift", "stroke_m=2e-5@0.2,force_N=5@0.1,accel_m_s2=0.2@0.1"]
COLOURED = DRIFT + ["--hum", "50:force_N=8,accel_m_s2=0.3,stroke_m=1e-5:harmonics=0.3,0.1", "--pink", "force_N=3"]
KINDS = {"white": [], "drift": DRIFT, "coloured": COLOURED,
         "all": COLOURED + ["--offsets", "random:qs_stroke_m=0,qs_force_N=0", "--gains", "random:qs_force_N=0"]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--cases", required=True, help="KIND:SEED:EFFECT,... (kinds: " + ", ".join(KINDS) + ")")
    ap.add_argument("--baseline", default=None, help="damper sets for every case (a params TOML); default: each its own")
    args = ap.parse_args()
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    import lsdjax as L
    from lsdjax._cli import enable_compilation_cache

    enable_compilation_cache()
    sys.path.insert(0, str(HERE))
    from _machine import stamp

    print(stamp())
    print(f"- command: python benchmarks/unit_coverage.py --cases {args.cases}" + (" --baseline B" if args.baseline else ""))
    print("\n| kind | seed | parameter | estimate | truth | z | scale factor | units | wall s |\n|---|---|---|---|---|---|---|---|---|")
    for case in args.cases.split(","):
        kind, seed, effect = case.split(":")
        if kind not in KINDS:
            raise SystemExit(f"unknown kind {kind!r}: choose from {', '.join(KINDS)}")
        d = args.out / f"{kind}-{seed}-{effect}"
        campaign = d / "campaign"
        if not (campaign / "manifest.toml").exists():
            subprocess.run([sys.executable, "-m", "lsdjax.synth", "--out", str(campaign), "--seed", seed, "--conceal", effect,
                            *KINDS[kind]], check=True, cwd=ROOT, capture_output=True, text=True)
        t0 = time.perf_counter()
        diag = L.diagnose(campaign, effects=effect, learn="never", progress=False, baseline=args.baseline,
                          checkpoint_dir=d / "checkpoints", resume=True)
        wall = time.perf_counter() - t0
        truth = tomllib.loads((campaign / "truth.toml").read_text())
        true = next(e for e in truth["effects"] if e["name"] == effect)["parameters"]
        note = next((n for n in diag.notes if n.kind == "units_disagree"), None)
        rows = []
        for p, x in true.items():
            key = f"{effect}.{p}"
            if key not in diag.winner_values:
                print(f"| {kind} | {seed} | {key} | not found ({diag.finding}) | {x:.5g} | - | - | - | {wall:.0f} |")
                continue
            v, se = diag.winner_values[key], diag.winner_std_error[key]
            row = (note.values["widened"].get(key) if note else None) or {}
            units = len(row.get("units", [])) if row else "-"
            factor = f"{row['factor']:.2f}" if row else "below 1"
            print(f"| {kind} | {seed} | {key} | {v:.5g} +- {se:.3g} | {x:.5g} | {(v - x) / se:+.2f} | {factor} | {units} | {wall:.0f} |")
            rows.append({"case": case, "parameter": key, "value": v, "se": se, "truth": x, "factor": row.get("factor"),
                         "units": row.get("units"), "unit_values": row.get("values"), "unit_errors": row.get("errors")})
        with open(args.out / "results.jsonl", "a") as f:
            for r in rows:
                f.write(json.dumps(r, default=str) + "\n")


if __name__ == "__main__":
    main()
