"""``python -m lsdjax.diagnose``: find the physics the model is missing.

``python -m lsdjax.diagnose [--data DIR] [--out DIR] [--effects all|name,...] [--resume]``
is a thin face over :func:`lsdjax.diagnose`: it fits the paper's model to a campaign (the
stages of ``lsdjax.fit``), locates where its 3-DOF predictions and the recordings disagree,
fits every candidate effect of the catalogue (``--list`` prints it), scores them by an
information criterion and by held-out prediction, and writes ``report.md``,
``diagnosis.toml`` and figures to ``--out`` (default ``out/diagnose``).  It never reads
``truth.toml``.  Stages are checkpointed in ``--out/.checkpoints``: ``--resume`` continues an
interrupted run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import __version__
from ..errors import check_folder
from .._cli import (default_data_path, enable_compilation_cache, finish_checkpoints, load_dataset_arg,
                    load_parameter_set_arg, open_checkpoints, run_cli)
from ._beyond import GN_ITERATIONS

# bumped whenever a stage's checkpointed result changes form, so --resume refuses (with a clear
# error) checkpoints an older lsdjax wrote instead of failing on them; 6: the Diagnosis carries
# its dataset, effects and fixed parameters; 7: the stage beyond the catalogue (a Discovery, not a learned term);
# 9: the held-out and pair fits in layouts cut to their members
CHECKPOINT_LAYOUT = 9


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lsdjax.diagnose", description="Locate, name and model missing physics.")
    ap.add_argument("--data", default=None, help="dataset folder (default: the bundled data/synthetic-campaign)")
    ap.add_argument("--out", default="out/diagnose", help="output folder")
    ap.add_argument("--effects", default="all", help="all | catalogue names, comma separated")
    ap.add_argument("--config", default=None, help="fixed parameters (lsd-params/1), default configs/paper.toml")
    ap.add_argument("--baseline", default=None, help="params.toml of an earlier lsdjax.fit (or a diagnosis's baseline_params.toml): "
                    "use its damper sets instead of identifying them again")
    ap.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoints")
    ap.add_argument("--fresh", action="store_true", help="discard the checkpoints another run left in --out")
    ap.add_argument("--list", action="store_true", help="print the catalogue of candidate effects, the places beyond it, and exit")
    ap.add_argument("--max-iterations", type=int, default=10, help="Levenberg-Marquardt iterations per fit")
    ap.add_argument("--learn", default="auto", choices=("auto", "always", "never"),
                    help="look beyond the catalogue (where physics is missing, its form, the model with it): when the best model leaves structure (auto), always, never")
    ap.add_argument("--learn-steps", type=int, default=GN_ITERATIONS, help="Gauss-Newton iterations of each place's form beyond the catalogue, at most")
    ap.add_argument("--no-polish", action="store_true", help="name the winner's values from the screening fit, without "
                    "refitting it with each damper's discharge coefficient free")
    ap.add_argument("--no-offsets", action="store_true", help="take every recorded series as zeroed (default: a zero offset per "
                    "series is estimated with the physics)")
    ap.add_argument("--no-gains", action="store_true", help="take the force transducers as calibrated (default: a gain per force "
                    "transducer is estimated with the physics)")
    ap.add_argument("--noise-model", default="free fall", choices=("free fall", "white"),
                    help="each channel's noise: modelled from the drops' free fall, colour included (default), or white")
    args = ap.parse_args(argv)
    from ._api import Progress

    progress = Progress()

    def body():
        if args.list:
            from ..catalogue import CATALOGUE

            from ..physics.discovered_term import PLACES

            for cand in CATALOGUE.values():
                print(cand.describe())
            print("\nbeyond the catalogue (--learn): the places a term may be missing at, and their libraries")
            for place in PLACES.values():
                print(f"{place.name}: {place.title} [{place.where}]; {place.target} in {place.unit}; "
                      f"terms {', '.join(t.name for t in place.terms)} ({', '.join(f'{k} = {v}' for k, v in place.symbols.items())})")
            return 0
        return _run(args, progress)

    return run_cli(body, "lsdjax.diagnose", progress.message)


def _run(args, progress) -> int:
    from ..catalogue import parse_effects
    from ._api import check_options, diagnose

    # every option first, worded with its flag, before anything touches --out
    check_options(max_iterations=args.max_iterations, learn=args.learn, learn_steps=args.learn_steps, cli=True)
    effects = parse_effects(args.effects)
    data_dir = Path(args.data) if args.data else default_data_path()
    dataset = load_dataset_arg(data_dir, "--data")  # the records only: truth.toml is never opened
    cfg = Path(args.config).resolve() if args.config else None
    pset = load_parameter_set_arg(cfg, "--config") if cfg else None
    baseline = load_parameter_set_arg(Path(args.baseline), "--baseline") if args.baseline else None
    out = check_folder(Path(args.out), "--out")
    enable_compilation_cache()
    ck = open_checkpoints(out, [str(data_dir.resolve()), effects, str(cfg), args.max_iterations, str(args.baseline),
                                args.learn, args.learn_steps, args.no_polish, __version__, CHECKPOINT_LAYOUT,
                                args.no_offsets, args.no_gains, args.noise_model], args.resume,
                          progress.message, fresh=args.fresh)
    diag = diagnose(dataset, effects=effects, baseline=baseline, config=pset, progress=progress,
                    max_iterations=args.max_iterations, learn=args.learn, learn_steps=args.learn_steps,
                    polish=not args.no_polish, checkpoint_dir=ck, resume=args.resume, offsets=not args.no_offsets,
                    gains=not args.no_gains, noise_model=args.noise_model)
    files = diag.save(out)
    finish_checkpoints(ck)
    progress.message(f"finding: {diag.finding}" + (f" (partial: chi2/N {diag.explained['chi2_per_sample_after']:.3g} left)"
                                                  if diag.partial else "")
                     + (f"; tentative second effect: {diag.tentative['pair']}" if diag.tentative else ""))
    for line in diag.located.findings[:3]:
        progress.message(f"located: {line}")
    progress.message(f"wrote {', '.join(str(f) for f in files)} ({diag.timings['total']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
