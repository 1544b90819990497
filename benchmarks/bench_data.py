"""Benchmark: load a full test campaign with ``lsdjax.data.load_dataset``.

Writes, to a temporary folder, a campaign the size of the paper's: four
quasi-static files of 11,400 rows x 3 columns (one per damper, 30 Hz) and two
drop files of 2,500 rows x 13 columns (5 kHz, four dampers with stroke, main
and aux force; no accelerometer), then times ``load_dataset`` (best of 5,
after one warm-up read) and also ``write_dataset`` once.

Run:  python benchmarks/bench_data.py [--repeat N]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lsdjax.data import load_dataset, write_dataset
from lsdjax.data._example import example_drop, example_quasi_static


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def campaign():
    tests = [example_quasi_static(k, rows=11_400) for k in (1, 2, 3, 4)]
    tests += [example_drop(c, rows=2_500, accel=False) for c in (1, 2)]
    return tests


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)

    tests = campaign()
    cells = sum(t.n_samples * len(t.columns()) for t in tests)
    print("lsdjax.data benchmark: load_dataset on a full campaign")
    print(f"date      {_dt.datetime.now().astimezone().isoformat(timespec='seconds')}")
    print(f"machine   {platform.platform()}; {cpu_model()}")
    print(f"cpus      {os.cpu_count()}")
    print(f"python    {sys.version.split()[0]}; numpy {np.__version__}")
    print("campaign  4 quasi-static x 11400 rows x 3 cols, 2 drop x 2500 rows x 13 cols "
          f"({cells} cells)")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "campaign"
        t0 = time.perf_counter()
        write_dataset(out, "bench-campaign", "SYNTHETIC benchmark campaign", tests, synthetic=True)
        t_write = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in out.iterdir())
        print(f"files     {len(list(out.iterdir()))} files, {size / 1e6:.2f} MB")
        ds = load_dataset(out)  # warm-up (imports, disk cache)
        assert len(ds) == len(tests)
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            load_dataset(out)
            times.append(time.perf_counter() - t0)
    print(f"write_dataset  {t_write * 1e3:8.1f} ms (once)")
    print(f"load_dataset   {min(times) * 1e3:8.1f} ms (best of {args.repeat}; "
          f"median {sorted(times)[len(times) // 2] * 1e3:.1f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
