"""``python -m lsdjax.fit``: identify every damper's parameters from a campaign of recordings.

A thin face over :func:`lsdjax.identify` (stages ``qs``, ``drop``, ``validate``; see
:mod:`lsdjax.fit._identify`): parse and check the options, call it with a checkpoint folder
``--out/.checkpoints`` (so ``--resume`` continues an interrupted run), save its
:class:`~lsdjax.fit.Identification` (``params.toml``, ``report.md``, figures) and print a summary.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .. import __version__
from ..errors import check_folder
from .._cli import (default_data_path, enable_compilation_cache, finish_checkpoints, load_dataset_arg,
                    load_parameter_set_arg, open_checkpoints, run_cli)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lsdjax.fit", description="Identify damper parameters from recordings.")
    ap.add_argument("--dampers", default="all", help="all | damper numbers, e.g. 1,3")
    ap.add_argument("--data", default=None, help="dataset folder (default: the bundled data/synthetic-campaign)")
    ap.add_argument("--out", default="out/fit", help="output folder")
    ap.add_argument("--config", default=None, help="fixed parameters (lsd-params/1), default configs/paper.toml")
    ap.add_argument("--stages", default="qs,drop,validate")
    ap.add_argument("--starts", type=int, default=1, help="number of starts (the paper's vector, then perturbed)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--window", type=int, default=31, help="Savitzky-Golay window for the drop strokes (odd, >= 5)")
    ap.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoints")
    ap.add_argument("--fresh", action="store_true", help="discard the checkpoints another run left in --out")
    ap.add_argument("--joint", action="store_true", help="after the two stages, refit all 8 parameters on all tests at once")
    ap.add_argument("--joint-iterations", type=int, default=15, help="Levenberg-Marquardt iterations of the joint refit")
    ap.add_argument("--no-offsets", action="store_true",
                    help="take the drop recordings as zeroed (default: each series' zero offset is estimated from its free fall and removed)")
    ap.add_argument("--no-gains", action="store_true",
                    help="take the main-force transducers as calibrated (default: each leg's main-force gain is profiled out of "
                         "the drop stage and divided out before the validation)")
    ap.add_argument("--no-calibration", action="store_true",
                    help="report the drop stage's estimates as they are (default: the local model's bias, measured on a 3-DOF "
                         "simulation of the fitted sets with the recordings' noise levels, is divided out of Cd and the gains)")
    args = ap.parse_args(argv)
    from ._identify import Progress

    progress = Progress()
    return run_cli(lambda: _run(args, progress), "lsdjax.fit", progress.message)


def _run(args, progress) -> int:
    from ._identify import check_options, identify, parse_dampers

    t0 = time.perf_counter()
    # every option first, worded with its flag, before anything touches --out
    stages = check_options(stages=args.stages, starts=args.starts, seed=args.seed, window=args.window, joint=args.joint,
                           joint_iterations=args.joint_iterations, cli=True)
    data_dir = Path(args.data) if args.data else default_data_path()
    dataset = load_dataset_arg(data_dir, "--data")
    dampers = parse_dampers(args.dampers, dataset.dampers(), flag="--dampers")
    cfg = Path(args.config).resolve() if args.config else None
    pset = load_parameter_set_arg(cfg, "--config") if cfg else None
    out = check_folder(Path(args.out), "--out")
    enable_compilation_cache()
    ck = open_checkpoints(out, [str(data_dir.resolve()), dampers, stages, args.starts, args.seed, args.window, args.joint,
                                args.joint_iterations, str(cfg), __version__, not args.no_offsets, not args.no_gains,
                                not args.no_calibration], args.resume, progress.message, fresh=args.fresh)
    result = identify(dataset, dampers, config=pset, starts=args.starts, joint=args.joint, progress=progress, stages=stages,
                      seed=args.seed, window=args.window, joint_iterations=args.joint_iterations, checkpoint_dir=ck,
                      resume=args.resume, offsets=not args.no_offsets, gains=not args.no_gains,
                      calibrate=not args.no_calibration)
    files = result.save(out)
    finish_checkpoints(ck)
    progress.message(f"wrote {files[0]}, {files[1]} and {len(files) - 2} figures ({time.perf_counter() - t0:.0f} s)")
    progress.message(result.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
