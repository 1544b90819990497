"""Warm ``python -m lsdjax.fit --dampers all`` of two checkouts, side by side in one run.

Run by hand from the repository root, with a second checkout (``git worktree add`` or a clone) of
the revision to compare against::

    python benchmarks/fit_versions.py --other /tmp/old --rounds 3 --out /tmp/fitv

Each checkout's ``src`` goes first on ``PYTHONPATH`` (the editable install otherwise imports this
one).  One warm-up fit each (its traced programs and compiled executables into the caches, which
both checkouts share), then ``--rounds`` rounds, the two alternating so a slow spell of the machine
falls on both.  Prints a markdown table: wall time and peak RSS of each process
(``/usr/bin/time``), the stage times of its report.md, and the largest relative difference between
the two params.toml's numbers.  Synthetic data only (the bundled campaign).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from _machine import stamp  # noqa: E402


def run(src: Path, out: Path) -> dict:
    """One fit with ``src`` first on the path: wall s, peak RSS GB, and report.md's stage times."""
    env = dict(os.environ, PYTHONPATH=str(src))
    cmd = ["/usr/bin/time", "-f", "TIME %e %M", sys.executable, "-m", "lsdjax.fit", "--dampers", "all", "--out", str(out),
           "--fresh"]
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"fit with {src} failed:\n{p.stderr[-2000:]}")
    wall, rss = re.findall(r"TIME ([0-9.]+) ([0-9]+)", p.stderr)[-1]
    stages = dict(re.findall(r"^- (\w+) stage: ([0-9.]+) s", (out / "report.md").read_text(), flags=re.M))
    return {"wall": float(wall), "rss": int(rss) / 1e6, "stages": stages}


def numbers(doc, path=""):
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from numbers(v, f"{path}.{k}")
    elif isinstance(doc, (int, float)) and not isinstance(doc, bool):
        yield path, float(doc)


def largest_difference(a: Path, b: Path) -> tuple[float, str]:
    x = dict(numbers(tomllib.loads(a.read_text())))
    y = dict(numbers(tomllib.loads(b.read_text())))
    worst = (0.0, "")
    for k in x.keys() & y.keys():
        if x[k] != 0 and "time" not in k:
            worst = max(worst, (abs(y[k] - x[k]) / abs(x[k]), k))
    return worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--other", required=True, help="the checkout to compare against (its root)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    versions = {"this": ROOT / "src", "other": Path(args.other).resolve() / "src"}
    rev = {k: subprocess.run(["git", "-C", str(v.parent), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True).stdout.strip() for k, v in versions.items()}
    print(stamp())
    print(f"- command: `python benchmarks/fit_versions.py --other {args.other} --rounds {args.rounds} --out {args.out}`")
    print(f"- this checkout {rev['this']} (with its uncommitted changes, if any), the other {rev['other']}\n")
    for k, src in versions.items():
        run(src, out / f"warmup-{k}")
    print("| round | checkout | wall s | peak RSS GB | stages (report.md) |")
    print("|---|---|---|---|---|")
    walls = {k: [] for k in versions}
    for i in range(args.rounds):
        for k, src in versions.items():
            r = run(src, out / f"{k}-{i}")
            walls[k].append(r["wall"])
            stages = ", ".join(f"{s} {v} s" for s, v in r["stages"].items())
            print(f"| {i} | {k} ({rev[k]}) | {r['wall']:.1f} | {r['rss']:.2f} | {stages} |", flush=True)
    best = {k: min(v) for k, v in walls.items()}
    diff, where = largest_difference(out / "other-0" / "params.toml", out / "this-0" / "params.toml")
    print(f"\nbest of each: this {best['this']:.1f} s, other {best['other']:.1f} s, ratio other/this "
          f"{best['other'] / best['this']:.2f}; params.toml largest relative difference {diff:.1e} ({where})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
