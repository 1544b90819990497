"""``lsdjax.identify`` on campaigns whose drop transducers carry zero offsets and gain errors.

Each campaign is ``lsdjax.synth`` with ``--offsets random:qs_stroke_m=0,qs_force_N=0 --gains
random:qs_force_N=0`` (every drop series offset, 1 % force gains, the quasi-static tests clean;
``--no-gains``: the offsets only) and
optionally the coloured noise of ``null_campaigns.py``; the fit is run with the free-fall zeroing
(the default) and without it (``offsets=False``), and each damper's parameters are compared with
truth.toml.  Synthetic data only.

Usage::

    python benchmarks/fit_offsets.py --out /tmp/fit_offsets --seeds 1,2,3

Prints, per campaign and setting, the largest relative error of the compressibility parameters
(air content, bulk modulus, its slope) and of the discharge coefficient over the four dampers.
"""

from __future__ import annotations

import argparse
import datetime
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from _machine import describe  # noqa: E402
from null_campaigns import OFFSETS, SYNTH  # noqa: E402

COMPRESSIBILITY = ("air_content", "liquid_bulk_modulus_Pa", "bulk_modulus_slope")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--coloured", action="store_true", help="add the coloured noise of null_campaigns.py")
    ap.add_argument("--no-gains", action="store_true", help="offsets only: the force transducers calibrated")
    args = ap.parse_args(argv)
    import lsdjax as L
    from lsdjax.data import load_dataset, load_truth

    root = Path(args.out)
    root.mkdir(parents=True, exist_ok=True)
    print(f"- machine: {describe()}; {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC")
    print(f"- command: `python benchmarks/fit_offsets.py --out {args.out} --seeds {args.seeds}"
          f"{' --coloured' if args.coloured else ''}{' --no-gains' if args.no_gains else ''}`\n")
    print("| seed | free-fall zeroing | max compressibility error | max Cd error | offsets estimated (beyond 3 SE) | wall s |")
    print("|---|---|---|---|---|---|")
    for seed in [int(s) for s in args.seeds.split(",")]:
        data = root / f"offsets-s{seed}"
        extra = SYNTH["coloured"] if args.coloured else []
        subprocess.run([sys.executable, "-m", "lsdjax.synth", "--out", str(data), "--seed", str(seed), "--overwrite",
                        *(OFFSETS if args.no_gains else SYNTH["offsets"]), *extra], check=True, cwd=ROOT, capture_output=True, text=True)
        ds = load_dataset(data)
        truth = load_truth(data)["parameters"]["damper"]
        for offsets in (True, False):
            t0 = time.perf_counter()
            ident = L.identify(ds, stages=("qs", "drop"), progress=False, offsets=offsets)
            wall = time.perf_counter() - t0
            err = lambda keys: max(abs(ident.sets[d][k] / truth[str(d)][k] - 1) for d in ident.sets for k in keys)  # noqa: E731
            offs = ident.nuisance["offsets"] if ident.nuisance else []
            n_sig = sum(o.significant for o in offs)
            print(f"| {seed} | {'on' if offsets else 'off'} | {100 * err(COMPRESSIBILITY):.2f} % | "
                  f"{100 * err(('discharge_coefficient',)):.2f} % | {f'{len(offs)} ({n_sig})' if offs else '-'} | {wall:.0f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
