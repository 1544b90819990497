"""``lsdjax.identify`` on campaigns whose drop transducers carry zero offsets and gain errors.

Each campaign is ``lsdjax.synth`` with ``--offsets random:qs_stroke_m=0,qs_force_N=0 --gains
random:qs_force_N=0`` (every drop series offset, 1 % force gains, the quasi-static tests clean;
``--no-gains``: the offsets only) and
optionally the coloured noise of ``null_campaigns.py``; the fit is run with each of ``--settings``
(free-fall zeroing, profiled main-force gains, the local-model calibration, each on or off), and
each damper's parameters and gains are compared with truth.toml.  Synthetic data only.

Usage::

    python benchmarks/fit_offsets.py --out /tmp/fit_offsets --seeds 1,2,3

Prints, per campaign and setting, the largest relative error of the compressibility parameters
(air content, bulk modulus, its slope) and of the discharge coefficient over the four dampers, how
many coefficients and gains lie within two standard errors of the truth, and the offsets found.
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
from null_campaigns import OFFSETS, SYNTH  # noqa: E402

COMPRESSIBILITY = ("air_content", "liquid_bulk_modulus_Pa", "bulk_modulus_slope")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--coloured", action="store_true", help="add the coloured noise of null_campaigns.py")
    ap.add_argument("--no-gains", action="store_true", help="offsets only: the force transducers calibrated")
    ap.add_argument("--settings", default="111,110,100,011",
                    help="identify settings to compare, each three digits: offsets, gains, calibrate (1 on, 0 off)")
    args = ap.parse_args(argv)
    import lsdjax as L
    from lsdjax.data import load_dataset, load_truth

    L.enable_compilation_cache()
    root = Path(args.out)
    root.mkdir(parents=True, exist_ok=True)
    print(stamp())
    print(f"- command: `python benchmarks/fit_offsets.py --out {args.out} --seeds {args.seeds} --settings {args.settings}"
          f"{' --coloured' if args.coloured else ''}{' --no-gains' if args.no_gains else ''}`\n")
    print("| seed | offsets | gains | calibration | max compressibility error | max Cd error | Cd within 2 SE | "
          "gains within 2 SE of truth | offsets estimated (beyond 3 SE) | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    settings = [tuple(x == "1" for x in s) for s in args.settings.split(",")]
    for seed in [int(s) for s in args.seeds.split(",")]:
        data = root / f"offsets-s{seed}{'-nogain' if args.no_gains else ''}{'-col' if args.coloured else ''}"
        extra = SYNTH["coloured"] if args.coloured else []
        subprocess.run([sys.executable, "-m", "lsdjax.synth", "--out", str(data), "--seed", str(seed), "--overwrite",
                        *(OFFSETS if args.no_gains else SYNTH["offsets"]), *extra], check=True, cwd=ROOT, capture_output=True, text=True)
        ds = load_dataset(data)
        doc = load_truth(data)
        truth = doc["parameters"]["damper"]
        applied = doc.get("sensors", {}).get("gains", {}).get("applied", {})
        true_gain = next(iter(applied.values())) if applied else {}
        for offsets, gains, calibrate in settings:
            t0 = time.perf_counter()
            ident = L.identify(ds, stages=("qs", "drop"), progress=False, offsets=offsets, gains=gains, calibrate=calibrate)
            wall = time.perf_counter() - t0
            err = lambda keys: max(abs(ident.sets[d][k] / truth[str(d)][k] - 1) for d in ident.sets for k in keys)  # noqa: E731
            cd_in = sum(abs(ident.sets[d]["discharge_coefficient"] - truth[str(d)]["discharge_coefficient"])
                        < 2 * ident.std_errors[d]["discharge_coefficient"] for d in ident.sets)
            nz = ident.nuisance or {}
            offs = nz.get("offsets") or []
            n_sig = sum(o.significant for o in offs)
            found = nz.get("gains")
            g_in = (f"{sum(abs(g.value - true_gain.get(f'main_force_N_{g.leg}', 1.0)) < 2 * g.std_error for g in found)}"
                    f"/{len(found)}") if found else "-"
            on = lambda b: "on" if b else "off"  # noqa: E731
            print(f"| {seed} | {on(offsets)} | {on(gains)} | {on(calibrate)} | {100 * err(COMPRESSIBILITY):.2f} % | "
                  f"{100 * err(('discharge_coefficient',)):.2f} % | {cd_in}/{len(ident.sets)} | {g_in} | "
                  f"{f'{len(offs)} ({n_sig})' if offs else '-'} | {wall:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
