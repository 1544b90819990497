"""``python -m lsdjax.fit``: identify every damper's parameters from a campaign of recordings.

Stages (``--stages``, default all three):

1. ``qs`` - per damper, air content, liquid bulk modulus and its slope, and the four seal
   friction parameters from its quasi-static test; all dampers in one vmapped problem.
2. ``drop`` - per damper, the orifice discharge coefficient from every drop condition at
   once, the local damper model driven by the Savitzky-Golay-filtered measured strokes.
3. ``validate`` - the full 3-DOF model with the mean set against every drop (Table 6).

Writes ``params.toml`` (lsd-params/1, loadable by ``lsdjax.simulate --config``),
``report.md`` and PNG figures to ``--out``.  Each stage is checkpointed, so ``--resume``
continues an interrupted run; ``params.toml`` is written atomically at the end.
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
from .._cli import default_data_path, enable_compilation_cache, open_checkpoints, run_cli  # noqa: F401 (re-exported)
from ..errors import LsdjaxError


class Progress:
    """Stage, damper batch, iteration and loss on one refreshed line on a terminal, plain lines otherwise."""

    def __init__(self, stream=sys.stderr):
        self.stream = stream
        self.tty = stream.isatty()
        self.t0 = time.perf_counter()

    def __call__(self, stage: str, dampers, iteration: int, cost):
        rr = np.sqrt(np.asarray(cost)).reshape(len(dampers), -1).min(axis=1)
        body = " ".join(f"d{d}={100 * r:.3f}%" for d, r in zip(dampers, rr))
        line = f"[{time.perf_counter() - self.t0:6.1f} s] {stage:5s} iteration {iteration:3d}  RRMS {body}"
        if self.tty:
            self.stream.write("\r" + line.ljust(110))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def message(self, text: str):
        self.stream.write(("\n" if self.tty else "") + text + "\n")
        self.stream.flush()


def _atomic_pickle(obj, path: Path):
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(obj, fh)
    os.replace(tmp, path)


def _parse_dampers(text: str, available: list[int]) -> list[int]:
    if text == "all":
        return list(available)
    try:
        out = sorted({int(x) for x in text.split(",")})
    except ValueError:
        raise LsdjaxError(f"--dampers {text!r}: expected all or numbers like 1,3") from None
    missing = [d for d in out if d not in available]
    if missing:
        raise LsdjaxError(f"--dampers {text!r}: the dataset has no recordings of damper(s) {missing} (it has {available})")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lsdjax.fit", description="Identify damper parameters from recordings.")
    ap.add_argument("--dampers", default="all", help="all | damper numbers, e.g. 1,3")
    ap.add_argument("--data", default=None, help="dataset folder (default: the bundled data/synthetic-campaign)")
    ap.add_argument("--out", default="out/fit", help="output folder")
    ap.add_argument("--config", default=None, help="fixed parameters (lsd-params/1), default configs/paper.toml")
    ap.add_argument("--stages", default="qs,drop,validate")
    ap.add_argument("--starts", type=int, default=1, help="number of starts (the paper's vector, then perturbed)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--window", type=int, default=31, help="Savitzky-Golay window for the drop strokes")
    ap.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoints")
    ap.add_argument("--joint", action="store_true", help="after the two stages, refit all 8 parameters on all tests at once")
    ap.add_argument("--joint-iterations", type=int, default=15, help="Levenberg-Marquardt iterations of the joint refit")
    args = ap.parse_args(argv)
    progress = Progress()
    return run_cli(lambda: _run(args, progress), "lsdjax.fit", progress.message)


def _run(args, progress: Progress) -> int:
    enable_compilation_cache()
    from .. import plots
    from ..data import load_dataset
    from ..params import DamperParams, ParameterSet, default_config_path, load_parameter_set, save_parameter_set
    from ._report import write_report
    from ._stages import combine, drop_stage, local_curves, qs_curves, qs_stage, validate

    timings = {}
    t_all = time.perf_counter()
    stages = [s.strip() for s in args.stages.split(",") if s.strip()]
    bad = [s for s in stages if s not in ("qs", "drop", "validate")]
    if bad or not stages:
        raise LsdjaxError(f"--stages {args.stages!r}: choose from qs, drop, validate")
    if args.starts < 1:
        raise LsdjaxError("--starts must be at least 1")
    if args.joint_iterations < 1:
        raise LsdjaxError("--joint-iterations must be at least 1")
    data_dir = Path(args.data) if args.data else default_data_path()
    dataset = load_dataset(data_dir)
    dampers = _parse_dampers(args.dampers, dataset.dampers())
    cfg = Path(args.config) if args.config else default_config_path()
    pset = load_parameter_set(cfg)
    base = pset.parameters("mean")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ck = open_checkpoints(out, [str(data_dir.resolve()), dampers, stages, args.starts, args.seed, args.window, args.joint,
                                args.joint_iterations, str(cfg.resolve()), __version__], args.resume, progress.message)

    def stage_run(name, fn):
        done = ck / f"{name}.pkl"
        if done.exists():
            progress.message(f"{name} stage: loaded from checkpoint")
            return pickle.loads(done.read_bytes())
        lm = ck / f"{name}_lm.npz"
        state = dict(np.load(lm)) if (args.resume and lm.exists()) else None
        t = time.perf_counter()
        batch = {"qs": qs_d, "joint": [d for d in dampers if d in qs_d]}.get(name, dampers)
        res = fn(progress=lambda i, c: progress(name, batch, i, c),
                 checkpoint=lambda s: np.savez(lm.with_suffix(".tmp.npz"), **s) or os.replace(lm.with_suffix(".tmp.npz"), lm),
                 resume=state)
        timings[f"{name} stage"] = time.perf_counter() - t
        _atomic_pickle(res, done)
        return res

    notes = []
    qs_d = [d for d in dampers if any(t.damper == d for t in dataset.quasi_static())] or dampers
    qs = drop = None
    if "qs" in stages:
        qs = stage_run("qs", lambda **kw: qs_stage(dataset, dampers, base, starts=args.starts, seed=args.seed, **kw))
    else:
        from ._stages import StageResult
        from . import _transforms as T

        qs = StageResult("qs", T.QS_NAMES, dampers, {}, {}, {}, {}, {}, 0, {}, 1, np.zeros((1, 0)),
                         {d: "quasi-static stage not run" for d in dampers})
    if "drop" in stages:
        drop = stage_run("drop", lambda **kw: drop_stage(dataset, dampers, base, qs, window=args.window, starts=args.starts,
                                                         seed=args.seed, **kw))
    joint = None
    if args.joint:
        if qs is None or drop is None or "drop" not in stages or "qs" not in stages:
            raise LsdjaxError("--joint needs both the qs and the drop stages")
        from ._stages import joint_stage

        joint = stage_run("joint", lambda **kw: joint_stage(dataset, dampers, base, qs, drop, window=args.window,
                                                        max_iterations=args.joint_iterations, **kw))
    for stage in (qs, drop, joint):
        if stage is None:
            continue
        for d, why in stage.skipped.items():
            notes.append(f"damper {d}: {stage.stage} stage could not identify {', '.join(stage.names)}: {why}; "
                         "the start vector / other dampers' mean is used instead.")
        for d, ok in stage.converged.items():
            if not ok:
                notes.append(f"damper {d}: {stage.stage} stage did not converge in {stage.iterations} iterations.")
        if args.starts > 1:
            for d, k in stage.starts_reaching_best.items():
                notes.append(f"damper {d}, {stage.stage} stage: {k} of {args.starts} starts reached the best optimum.")
    if joint is not None:
        for d, r in joint.rrms.items():
            notes.append(f"damper {d}: joint refit of all 8 parameters, combined RRMS {100 * r['joint']:.3f} % "
                         f"(from {100 * joint.rrms_start[d]['joint']:.3f} % after the two stages); its values are the ones reported.")
    for d, errs in qs.std_error.items():
        for n, e in errs.items():
            v = qs.params[d][n]
            if e > 0.5 * abs(v):
                notes.append(f"damper {d}: {n} is not identifiable from the quasi-static test (standard error "
                             f"{e:.3g} against a value of {v:.3g}); it stays near its start value under the fit's weak prior.")
    sets, se, mean, std = combine(dampers, qs, drop, joint)
    validation, sims = {}, {}
    if "validate" in stages:
        t = time.perf_counter()
        validation, sims = validate(dataset, base, mean)
        timings["validate stage"] = time.perf_counter() - t
        for c, row in validation.items():
            for ch, v in row.items():
                if isinstance(v, str):
                    notes.append(f"condition {c}: {ch} was not recorded, so it is not validated.")
    if not dataset.drops():
        notes.append("no drop tests: the discharge coefficient is not identified and nothing is validated.")

    # ---------------------------------------------------------------- outputs
    figures = []
    qsc = qs_curves(dataset, [d for d in dampers if d in qs.params], base, sets)
    if qsc:
        figures.append(plots.qs_overlays(qsc, out / "fig7_quasi_static.png"))
    if drop is not None and drop.params:
        figures.append(plots.local_overlays(local_curves(dataset, dampers, base, sets, args.window), out / "fig10_local_damper.png"))
    if sims:
        rows = {}
        for t in dataset.drops():
            m = sims[t.condition]
            meanof = lambda ch: np.mean(list(ch.values()), axis=0) if ch else None
            rows[t.condition] = {"t": t.time_s, "model": {k: np.interp(t.time_s, m["time_s"], m[k]) for k in
                                                            ("stroke_m", "main_force_N", "aux_force_N", "accel_m_s2")},
                                 "measured": {"stroke_m": meanof(t.stroke_m), "main_force_N": meanof(t.main_force_N),
                                              "aux_force_N": meanof(t.aux_force_N), "accel_m_s2": t.accel_m_s2}}
        figures += plots.validation_overlays(rows, out / "fig11-14_validation")
    hist = {s.stage: (s.dampers if s.stage == "drop" else [d for d in dampers if d in s.params], s.history)
            for s in (qs, drop, joint) if s is not None and s.history.size}
    if hist:
        figures.append(plots.loss_curves(hist, out / "loss_curves.png"))

    std_err = {d: {k: v for k, v in se[d].items()} for d in dampers}
    result = ParameterSet(
        dampers={d: DamperParams(**sets[d]) for d in dampers}, mean=DamperParams(**mean), std_error=std_err,
        constants=pset.constants, vehicle=pset.vehicle, smoothing=pset.smoothing,
        extra={"source": f"lsdjax.fit {__version__} on {data_dir}", "lsdjax": {"mean_std_dev": std,
               "fit": {"dataset": str(data_dir), "dampers": dampers, "stages": stages, "starts": args.starts,
                                         "joint": args.joint}}},
    )
    save_parameter_set(result, out / "params.toml")
    timings["total"] = time.perf_counter() - t_all
    write_report(out / "report.md", dataset=dataset, dampers=dampers, qs=qs, drop=drop, sets=sets, se=se, mean=mean, std=std,
                 validation=validation, notes=notes, figures=figures, timings=timings)
    progress.message(f"wrote {out / 'params.toml'}, {out / 'report.md'} and {len(figures)} figures ({timings['total']:.0f} s)")
    for d in dampers:
        progress.message(f"damper {d}: " + ", ".join(f"{k} {v:.4g}" for k, v in sets[d].items()))
    for c, row in sorted(validation.items()):
        progress.message(f"validation condition {c}: " + ", ".join(f"{k} RRMS {100 * v:.2f} %" if not isinstance(v, str) else f"{k} {v}"
                                                                   for k, v in row.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
