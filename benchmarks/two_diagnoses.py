"""Two diagnoses in one process: the bundled campaign's, then a null campaign with the same shapes.

What the second one pays once the first has compiled its programs (the test suite's pair,
tests/test_diagnose.py: the same candidates, the null campaign with drift, hum, pink noise,
offsets and gains).  Run by hand:

    LSDJAX_JAX_CACHE=$(mktemp -d) python benchmarks/two_diagnoses.py --baseline B [--out DIR] [--effects ...]

(an empty compilation cache: the first diagnosis compiles everything; default effects
body_flexibility,strut_compliance).

``B``: a params.toml of the bundled campaign's fit (``python -m lsdjax.fit --dampers all --out X``).
Prints each diagnosis's wall time, its stage timings and its finding.
"""

import argparse
import os
import tempfile
import time
import tomllib
from pathlib import Path

os.environ.setdefault("EQX_ON_ERROR", "nan")  # as the commands set it: the solves can be cached

from lsdjax.diagnose.__main__ import main  # noqa: E402
from lsdjax.synth import make_campaign, parse_sensor_errors  # noqa: E402

# the suite's null campaign (tests/test_diagnose.py, NULL_SENSORS)
NULL_SENSORS = dict(drift="stroke_m=2e-5@0.2,force_N=5@0.1,accel_m_s2=0.2@0.1",
                    hum="50:force_N=8,accel_m_s2=0.3:harmonics=0.3,0.1", pink="force_N=3",
                    offsets="random:qs_stroke_m=0,qs_force_N=0", gains="random:qs_force_N=0")


def timings(out: Path) -> str:
    text = (out / "report.md").read_text().split("## Timings", 1)[1]
    return "; ".join(line[2:] for line in text.splitlines() if line.startswith("* "))


def run() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", required=True)
    ap.add_argument("--out", default=None)
    ap.add_argument("--effects", default="body_flexibility,strut_compliance")
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="two_diagnoses_"))
    common = ["--effects", args.effects, "--baseline", args.baseline, "--max-iterations", "6"]
    t0 = time.perf_counter()
    assert main(["--out", str(out / "bundled"), *common]) == 0
    t1 = time.perf_counter()
    data = make_campaign(out / "null_campaign", seed=5, sensors=parse_sensor_errors(**NULL_SENSORS))
    t2 = time.perf_counter()
    assert main(["--data", str(data), "--out", str(out / "null"), *common]) == 0
    t3 = time.perf_counter()
    for name, dt in (("bundled", t1 - t0), ("null", t3 - t2)):
        doc = tomllib.loads((out / name / "diagnosis.toml").read_text())
        print(f"{name}: {dt:.1f} s, finding {doc['finding']}; {timings(out / name)}")
    print(f"(the null campaign's simulation: {t2 - t1:.1f} s; outputs in {out})")


if __name__ == "__main__":
    run()
