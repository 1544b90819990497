"""``python -m lsdjax.diagnose``: find the physics the model is missing.

``python -m lsdjax.diagnose [--data DIR] [--out DIR] [--effects all|name,...] [--resume]``
fits the paper's model to a campaign (the stages of ``lsdjax.fit``), locates where its 3-DOF
predictions and the recordings disagree, fits every candidate effect of the catalogue
(``--list`` prints it), scores them by an information criterion and by held-out prediction,
and writes ``report.md``, ``diagnosis.toml`` and figures to ``--out`` (default
``out/diagnose``).  It never reads ``truth.toml``.  Stages are checkpointed:
``--resume`` continues an interrupted run.
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from .. import __version__
from .._cli import run_cli
from ..errors import LsdjaxError


# bumped whenever a stage's checkpointed result changes form, so --resume refuses (with a clear
# error) checkpoints an older lsdjax wrote instead of failing on them; 2: held-out per-channel
# chi-squares; 3: the polishing fit; 4: the quasi-static tests carried along (a residual more per member);
# 5: the carry keeps its refit at neutral
CHECKPOINT_LAYOUT = 5


class Progress:
    def __init__(self, stream=None):
        self.stream, self.t0 = stream or sys.stderr, time.perf_counter()  # sys.stderr when called, not when defined

    def __call__(self, stage, iteration, cost):
        c = np.asarray(cost)
        self.stream.write(f"[{time.perf_counter() - self.t0:6.1f} s] {stage:12s} iteration {iteration:3d}  "
                          f"best cost {np.nanmin(c):.4g}  members {c.size}\n")
        self.stream.flush()

    def message(self, text):
        self.stream.write(text + "\n")
        self.stream.flush()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lsdjax.diagnose", description="Locate, name and model missing physics.")
    ap.add_argument("--data", default=None, help="dataset folder (default: the bundled data/synthetic-campaign)")
    ap.add_argument("--out", default="out/diagnose", help="output folder")
    ap.add_argument("--effects", default="all", help="all | catalogue names, comma separated")
    ap.add_argument("--config", default=None, help="fixed parameters (lsd-params/1), default configs/paper.toml")
    ap.add_argument("--baseline", default=None, help="params.toml of an earlier lsdjax.fit (or a diagnosis's baseline_params.toml): "
                    "use its damper sets instead of identifying them again")
    ap.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoints")
    ap.add_argument("--list", action="store_true", help="print the catalogue of candidate effects and exit")
    ap.add_argument("--max-iterations", type=int, default=10, help="Levenberg-Marquardt iterations per fit")
    ap.add_argument("--learn", default="auto", choices=("auto", "always", "never"),
                    help="fit a learned residual term and state its sparse form: when the best model leaves structure (auto), always, never")
    ap.add_argument("--learn-steps", type=int, default=150, help="Adam steps for the learned residual term")
    ap.add_argument("--no-polish", action="store_true", help="name the winner's values from the screening fit, without "
                    "refitting it with each damper's discharge coefficient free")
    args = ap.parse_args(argv)
    progress = Progress()

    def body():
        if args.list:
            from ..catalogue import CATALOGUE

            for cand in CATALOGUE.values():
                print(cand.describe())
            return 0
        return _run(args, progress)

    return run_cli(body, "lsdjax.diagnose", progress.message)


def _run(args, progress) -> int:
    from .._cli import default_data_path, enable_compilation_cache, open_checkpoints

    enable_compilation_cache()
    from ..catalogue import parse_effects
    from ..data import load_dataset
    from ..params import default_config_path, load_parameter_set
    from ._report import write_outputs
    from ._run import diagnose

    effects = parse_effects(args.effects)
    if args.max_iterations < 1:
        raise LsdjaxError("--max-iterations must be at least 1")
    data_dir = Path(args.data) if args.data else default_data_path()
    dataset = load_dataset(data_dir)  # the records only: truth.toml is never opened
    cfg = Path(args.config) if args.config else default_config_path()
    base = load_parameter_set(cfg).parameters("mean")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    given = None
    if args.baseline:
        from ..params import IDENTIFIED

        bset = load_parameter_set(Path(args.baseline))
        given = {d: {k: float(getattr(p, k)) for k in IDENTIFIED} for d, p in bset.dampers.items()}
    ck = open_checkpoints(out, [str(data_dir.resolve()), effects, str(cfg.resolve()), args.max_iterations, str(args.baseline),
                                args.learn, args.learn_steps, args.no_polish, __version__, CHECKPOINT_LAYOUT], args.resume,
                          progress.message)

    def stage_cache(name, fn):
        path = ck / f"{name}.pkl"
        if path.exists():
            progress.message(f"{name}: loaded from checkpoint")
            return pickle.loads(path.read_bytes())
        progress.message(f"{name}: running")
        res = fn()
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(pickle.dumps(res))
        os.replace(tmp, path)
        return res

    def iterations(name):
        """(save after every iteration, the last saved state or None) of one batched fit."""
        path = ck / f"{name}.iterations.pkl"

        def save(state):
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_bytes(pickle.dumps(state))
            os.replace(tmp, path)

        state = pickle.loads(path.read_bytes()) if path.exists() else None
        if state is not None and not (ck / f"{name.split('.')[0]}.pkl").exists():
            progress.message(f"{name}: continuing from iteration {state['iteration']}")
        return save, state

    diag = diagnose(dataset, base, effects, progress=progress, message=progress.message, stage_cache=stage_cache,
                    max_iterations=args.max_iterations, given_sets=given, learn=args.learn, learn_steps=args.learn_steps,
                    iterations=iterations, polish=not args.no_polish)
    files = write_outputs(out, diag, dataset=dataset, data_dir=data_dir, effects=effects, pset=load_parameter_set(cfg))
    progress.message(f"finding: {diag.finding}")
    for line in diag.located_before.findings[:3]:
        progress.message(f"located: {line}")
    progress.message(f"wrote {', '.join(str(f) for f in files)} ({diag.timings['total']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
