"""The drop stage's own bias: the discharge coefficient and the profiled main-force gain that
``lsdjax.identify`` returns on lsdjax's own campaigns, with and without the local-model calibration.

The local damper model is driven by the Savitzky-Golay filtered recorded stroke; the filter window
and the stroke noise bias what it returns even when the model is exact.  Each campaign is
``lsdjax.synth --seed SEED`` with ``--noise none`` (no noise at all) or the default noise; each
identify runs the quasi-static and drop stages with gains profiled, for each window, calibrated or
not; or, with ``--data``, on campaigns made elsewhere (a folder with truth.toml: e.g. the null
campaigns of ``null_campaigns.py``, drops from the independent sharp-switch implementation).
Synthetic data only.

Usage::

    python benchmarks/local_model_bias.py --out /tmp/bias --noise none,default --windows 7,15,31

Prints a markdown table: noise, window, calibration, each damper's Cd error against truth.toml
(and in standard errors), each leg's gain.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("EQX_ON_ERROR", "nan")  # as the command lines: programs without host callbacks are cached

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from _machine import stamp  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise", default="none,default", help="comma list of lsdjax.synth --noise values")
    ap.add_argument("--windows", default="7,15,31")
    ap.add_argument("--calibrate", default="0,1",
                    help="comma list: 0 uncalibrated, 1 calibrated (each series' noise model simulated), white (white noise simulated)")
    ap.add_argument("--data", nargs="*", default=(),
                    help="existing campaign folders (with truth.toml) to fit instead of making them")
    args = ap.parse_args(argv)
    import lsdjax as L
    from lsdjax.data import load_dataset, load_truth

    L.enable_compilation_cache()
    root = Path(args.out)
    root.mkdir(parents=True, exist_ok=True)
    print(stamp())
    given = f" --data {' '.join(args.data)}" if args.data else f" --seed {args.seed} --noise {args.noise}"
    print(f"- command: `python benchmarks/local_model_bias.py --out {args.out}{given} "
          f"--windows {args.windows} --calibrate {args.calibrate}`\n")
    print("| campaign | window | calibration | Cd error per damper (z) | gain per leg | wall s |")
    print("|---|---|---|---|---|---|")
    campaigns = [(Path(d).name, Path(d)) for d in args.data] or [
        (f"noise {noise}", root / f"s{args.seed}-noise-{noise.replace('=', '').replace(',', '_')}") for noise in args.noise.split(",")]
    for label, data in campaigns:
        if not args.data:
            subprocess.run([sys.executable, "-m", "lsdjax.synth", "--out", str(data), "--seed", str(args.seed), "--overwrite",
                            "--noise", label.removeprefix("noise ")], check=True, cwd=ROOT, capture_output=True, text=True)
        ds = load_dataset(data)
        truth = load_truth(data)["parameters"]["damper"]
        for window in [int(w) for w in args.windows.split(",")]:
            for calibrate in [{"0": False, "1": True, "white": "white"}[c] for c in args.calibrate.split(",")]:
                t0 = time.perf_counter()
                ident = L.identify(ds, stages=("qs", "drop"), progress=False, window=window, calibrate=calibrate)
                wall = time.perf_counter() - t0
                cells = []
                for d in sorted(ident.sets):
                    cd, true = ident.sets[d]["discharge_coefficient"], truth[str(d)]["discharge_coefficient"]
                    cells.append(f"{100 * (cd / true - 1):+.2f} % ({(cd - true) / ident.std_errors[d]['discharge_coefficient']:+.1f})")
                gains = " ".join(f"{g.value:.4f}" for g in ident.nuisance["gains"])
                print(f"| {label} | {window} | { {False: 'off', True: 'on', 'white': 'on, white noise'}[calibrate] } | {', '.join(cells)} | {gains} | {wall:.0f} |",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
