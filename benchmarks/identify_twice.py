"""``lsdjax.identify`` called several times in one process: what a repeated identification costs.

The stages' residual functions are keyed by the values they close over, so a second call with the
same fixed parameters reuses the compiled Levenberg-Marquardt step, covariance and curves instead of
tracing them again.  Run by hand:

    python benchmarks/identify_twice.py [--calls 3]

Each call fits the bundled campaign's quasi-static and drop stages, offsets on and off in turn
(the data differ, the programs do not).  Prints each call's wall time and damper 1's Cd.
"""

import argparse
import os
import time

os.environ.setdefault("EQX_ON_ERROR", "nan")  # as the commands set it: the solves can be cached

import lsdjax as L  # noqa: E402
from lsdjax._cli import default_data_path  # noqa: E402


def run() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--calls", type=int, default=3)
    args = ap.parse_args()
    L.enable_compilation_cache()
    for k in range(args.calls):
        t = time.perf_counter()
        ident = L.identify(default_data_path(), stages=("qs", "drop"), progress=False, offsets=bool(k % 2))
        print(f"call {k}: {time.perf_counter() - t:.1f} s, damper 1 Cd {ident.sets[1]['discharge_coefficient']:.6f}", flush=True)


if __name__ == "__main__":
    run()
