"""``lsdjax.identify``: every damper's parameters from a campaign, as one call.

Follow one recording: :func:`lsdjax.data.load_dataset` -> :func:`qs_stage` (air content,
bulk modulus and its slope, seal friction from each quasi-static test) -> :func:`drop_stage`
(each damper's discharge coefficient from every drop) -> optionally :func:`joint_stage` (all
eight at once) -> :func:`combine` (per-damper sets, the mean set, the spread) ->
:func:`validate` (the 3-DOF model with the mean set against every drop) ->
:class:`Identification` (parameters, standard errors, RRMS, notes; ``.save`` writes
params.toml, report.md and the figures).  ``python -m lsdjax.fit`` is a thin face over it.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import sys
import time
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from ..data import Dataset, Gain, free_fall_offsets, load_dataset, remove_gains, remove_offsets
from ..errors import LsdjaxError, check_folder
from ..params import DamperParams, ParameterSet, default_config_path, load_parameter_set, save_parameter_set
from . import _transforms as T
from ._calibrate import LocalModelBias, calibrated, local_model_bias
from ._stages import StageResult, combine, combined_correlations, drop_stage, joint_stage, local_curves, qs_curves, qs_stage, validate

STAGES = ("qs", "drop", "validate")


class Progress:
    """Stage, damper batch, iteration and loss on one refreshed line on a terminal, plain lines otherwise.

    ``progress(stage, dampers, iteration, cost)`` after every Levenberg-Marquardt iteration;
    ``progress.message(text)`` for one line of news.  Pass your own object with these two
    methods to :func:`identify` to route them elsewhere.
    """

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.t0 = time.perf_counter()

    def __call__(self, stage: str, dampers, iteration: int, cost):
        rr = np.sqrt(np.asarray(cost)).reshape(len(dampers), -1).min(axis=1)
        body = " ".join(f"d{d}={100 * r:.3f}%" for d, r in zip(dampers, rr))
        line = f"[{time.perf_counter() - self.t0:6.1f} s] {stage:5s} iteration {iteration:3d}  RRMS {body}"
        self.stream.write(("\r" + line.ljust(110)) if self.tty else (line + "\n"))
        self.stream.flush()

    def message(self, text: str):
        self.stream.write(("\n" if self.tty else "") + text + "\n")
        self.stream.flush()


class _Silent:
    def __call__(self, *args):
        pass

    def message(self, text):
        pass


def _progress(progress) -> Progress:
    if progress is True:
        return Progress()
    if progress is False or progress is None:
        return _Silent()
    if not (callable(progress) and callable(getattr(progress, "message", None))):
        raise LsdjaxError("progress: expected True, False or an object with __call__(stage, dampers, iteration, cost) "
                          "and message(text)")
    return progress


def as_dataset(dataset: Union[Dataset, str, os.PathLike]) -> Dataset:
    """A :class:`lsdjax.data.Dataset`, loading it when given a folder."""
    return dataset if isinstance(dataset, Dataset) else load_dataset(Path(dataset))


def as_parameter_set(config: Union[ParameterSet, str, os.PathLike, None]) -> ParameterSet:
    """A :class:`lsdjax.ParameterSet`: ``None`` is the paper's (configs/paper.toml), a path is loaded."""
    if isinstance(config, ParameterSet):
        return config
    return load_parameter_set(Path(config) if config is not None else default_config_path())


def parse_dampers(dampers: Union[str, int, Sequence[int]], available: list[int], flag: str = "dampers") -> list[int]:
    """``"all"``, ``"1,3"``, ``2`` or ``[1, 3]`` as a sorted list of the dataset's damper numbers."""
    if isinstance(dampers, str):
        if dampers == "all":
            return list(available)
        try:
            out = sorted({int(x) for x in dampers.split(",")})
        except ValueError:
            raise LsdjaxError(f"{flag} {dampers!r}: expected all or numbers like 1,3") from None
    else:
        try:
            out = sorted({int(d) for d in ([dampers] if isinstance(dampers, (int, np.integer)) else dampers)})
        except (TypeError, ValueError):
            raise LsdjaxError(f"{flag} {dampers!r}: expected 'all', a damper number or a list of them") from None
    if not out:
        raise LsdjaxError(f"{flag} {dampers!r}: no damper chosen")
    missing = [d for d in out if d not in available]
    if missing:
        raise LsdjaxError(f"{flag} {dampers!r}: the dataset has no recordings of damper(s) {missing} (it has {available})")
    return out


@dataclasses.dataclass(frozen=True)
class Identification:
    """What :func:`identify` found.

    ``parameters``: a :class:`lsdjax.ParameterSet` with each damper's identified set, the mean
    set and the standard errors (save it, or pass it to :class:`lsdjax.Simulation` /
    :func:`lsdjax.sweep`).  ``std_errors``: damper -> parameter -> standard error (physical
    units).  ``rrms``: damper -> test label -> RRMS fraction of each stage's model at its optimum
    (the paper's Table 5).  ``validation``: condition -> channel -> RRMS of the 3-DOF model with
    the mean set (Table 6), or a reason string where a channel was not recorded.  ``nuisance``:
    ``{"offsets": [lsdjax.data.Offset, ...], "gains": [lsdjax.data.Gain, ...]}`` (transducer zeros
    from the free fall, main-force gains from the drop stage; ``None`` for what was not estimated,
    and ``nuisance`` itself ``None`` with neither).  ``dataset``: the recordings with both removed, as the
    stages after them saw them.  ``calibration``: the local model's bias factors divided out of the
    drop stage's estimates (:class:`lsdjax.fit.LocalModelBias`), ``None`` when not
    calibrated.  ``stages``: the
    :class:`StageResult` of each stage run.  ``notes``: sentences about identifiability,
    convergence and what was skipped.
    """

    parameters: ParameterSet
    std_errors: dict
    rrms: dict
    validation: dict
    stages: dict
    notes: list
    timings: dict
    dampers: list
    dataset: Dataset = dataclasses.field(repr=False)
    options: dict = dataclasses.field(repr=False)
    simulations: dict = dataclasses.field(repr=False, default_factory=dict)
    nuisance: Optional[dict] = None
    calibration: Optional[LocalModelBias] = None

    @property
    def sets(self) -> dict:
        """damper -> {parameter: value} of the eight identified parameters."""
        return {d: {k: float(getattr(p, k)) for k in T.BOUNDS} for d, p in self.parameters.dampers.items()}

    @property
    def mean(self) -> dict:
        """{parameter: value} of the mean set (used by the validation)."""
        return {k: float(getattr(self.parameters.mean, k)) for k in T.BOUNDS}

    def summary(self) -> str:
        """One line per damper and per validated condition."""
        lines = [f"damper {d}: " + ", ".join(f"{k} {v:.4g}" for k, v in s.items()) for d, s in self.sets.items()]
        for c, row in sorted(self.validation.items()):
            lines.append(f"validation condition {c}: " + ", ".join(
                f"{k} RRMS {100 * v:.2f} %" if not isinstance(v, str) else f"{k} {v}" for k, v in row.items()))
        return "\n".join(lines)

    # ------------------------------------------------------------------ figures
    def _base(self):
        return self.parameters.parameters("mean")

    def plot_quasi_static(self, path=None):
        """Fig. 7: each quasi-static test against the fitted model, with residuals: written to ``path`` (returns
        the path), or, without one, returned as a matplotlib Figure (for a notebook)."""
        from .. import plots

        qs = self.stages.get("qs")
        curves = qs_curves(self.dataset, [d for d in self.dampers if qs is not None and d in qs.params], self._base(), self.sets)
        if not curves:
            raise LsdjaxError("plot_quasi_static: no damper was identified from a quasi-static test")
        return plots.build_qs_overlays(curves) if path is None else plots.qs_overlays(curves, Path(path))

    def plot_local(self, path=None):
        """Fig. 10: the local damper model's force at each damper's set against every drop, with residuals:
        written to ``path`` (returns the path), or returned as a Figure."""
        from .. import plots

        if "drop" not in self.stages or not self.stages["drop"].params:
            raise LsdjaxError("plot_local: the drop stage identified no damper")
        curves = local_curves(self.dataset, self.dampers, self._base(), self.sets, self.options["window"])
        return plots.build_local_overlays(curves) if path is None else plots.local_overlays(curves, Path(path))

    def plot_validation(self, path_prefix=None):
        """Figs. 11-14: the 3-DOF model with the mean set against every drop, with residuals: one file per
        figure named from ``path_prefix`` (returns the paths), or ``{name: Figure}`` without one."""
        from .. import plots

        if not self.simulations:
            raise LsdjaxError("plot_validation: the validation stage was not run")
        rows = {}
        for t in self.dataset.drops():
            m = self.simulations[t.condition]
            mean_of = lambda ch: np.mean(list(ch.values()), axis=0) if ch else None
            rows[t.condition] = {"t": t.time_s, "model": {k: np.interp(t.time_s, m["time_s"], m[k]) for k in
                                                           ("stroke_m", "main_force_N", "aux_force_N", "accel_m_s2")},
                                 "measured": {"stroke_m": mean_of(t.stroke_m), "main_force_N": mean_of(t.main_force_N),
                                              "aux_force_N": mean_of(t.aux_force_N), "accel_m_s2": t.accel_m_s2}}
        return plots.build_validation_overlays(rows) if path_prefix is None else plots.validation_overlays(rows, Path(path_prefix))

    def plot_loss(self, path=None):
        """The loss (best RRMS^2 per damper) against the iteration of every stage: written to ``path`` (returns
        the path), or returned as a Figure."""
        from .. import plots

        hist = {s.stage: (s.dampers if s.stage == "drop" else [d for d in self.dampers if d in s.params], s.history)
                for s in self.stages.values() if s.history.size}
        if not hist:
            raise LsdjaxError("plot_loss: no stage ran an optimisation")
        return plots.build_loss_curves(hist) if path is None else plots.loss_curves(hist, Path(path))

    def figures(self, out_dir) -> list[Path]:
        """Every figure that applies, written into ``out_dir``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files = []
        qs = self.stages.get("qs")
        if qs is not None and any(d in qs.params for d in self.dampers) and self.dataset.quasi_static():
            files.append(self.plot_quasi_static(out / "fig7_quasi_static.png"))
        if "drop" in self.stages and self.stages["drop"].params:
            files.append(self.plot_local(out / "fig10_local_damper.png"))
        if self.simulations:
            files += self.plot_validation(out / "fig11-14_validation")
        if any(s.history.size for s in self.stages.values()):
            files.append(self.plot_loss(out / "loss_curves.png"))
        return files

    # ------------------------------------------------------------------ files
    def save(self, out_dir) -> list[Path]:
        """Write ``params.toml`` (lsd-params/1, loadable by ``lsdjax.simulate --config``), the figures and
        ``report.md`` into ``out_dir``; returns the paths (params.toml first, report.md second)."""
        from ._report import write_report

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        figures = self.figures(out)
        params = out / "params.toml"
        save_parameter_set(self.parameters, params)
        qs, drop = self.stages.get("qs"), self.stages.get("drop")
        std = self.parameters.extra.get("lsdjax", {}).get("mean_std_dev", {})
        report = write_report(out / "report.md", dataset=self.dataset, dampers=self.dampers, qs=qs, drop=drop, sets=self.sets,
                              se=self.std_errors, mean=self.mean, std=std, validation=self.validation, notes=self.notes,
                              figures=figures, timings=self.timings, nuisance=self.nuisance)
        return [params, Path(report), *figures]


def _not_run(names, dampers, why) -> StageResult:
    return StageResult("qs", names, dampers, {}, {}, {}, {}, {}, 0, {}, 1, np.zeros((1, 0)), {d: why for d in dampers})


def check_options(*, stages, starts, seed, window, joint, joint_iterations, cli: bool = False) -> list[str]:
    """Validate :func:`identify`'s options before any work; returns the stages as a list.

    ``cli``: word the errors with the command-line flags (``--joint-iterations``) instead of the
    keyword names (``joint_iterations``).
    """
    name = (lambda n: "--" + n.replace("_", "-")) if cli else (lambda n: n)
    stages = [s.strip() for s in (stages.split(",") if isinstance(stages, str) else stages) if str(s).strip()]
    bad = [s for s in stages if s not in STAGES]
    if bad or not stages:
        raise LsdjaxError(f"{name('stages')} {','.join(map(str, stages))!r}: choose from {', '.join(STAGES)}")
    for key, value, low in (("starts", starts, 1), ("joint_iterations", joint_iterations, 1)):
        if not isinstance(value, (int, np.integer)) or value < low:
            raise LsdjaxError(f"{name(key)} {value!r}: must be an integer of at least {low}")
    if not isinstance(seed, (int, np.integer)):
        raise LsdjaxError(f"{name('seed')} {seed!r}: must be an integer")
    # The Savitzky-Golay filter of the drop strokes fits a cubic: an odd window of at least 5 samples.
    if not isinstance(window, (int, np.integer)) or window < 5 or window % 2 == 0:
        raise LsdjaxError(f"{name('window')} {window!r}: the Savitzky-Golay window must be an odd number of samples, at least 5")
    if joint and not {"qs", "drop"} <= set(stages):
        raise LsdjaxError(f"{name('joint')}: needs both the qs and the drop stages")
    return stages


def identify(dataset, dampers="all", *, config=None, starts: int = 1, joint: bool = False, progress=True,
             stages: Sequence[str] = STAGES, seed: int = 0, window: int = 31, joint_iterations: int = 15,
             checkpoint_dir=None, resume: bool = False, offsets: bool = True, gains: bool = True,
             calibrate: bool = True) -> Identification:
    """Identify every damper's parameters from a campaign of recordings (the paper's section 4.3).

    ``dataset``: a :class:`lsdjax.data.Dataset` or its folder (lsd-recordings/1).  ``dampers``:
    ``"all"``, a number, a list or ``"1,3"``.  ``config``: the fixed parameters (a
    :class:`ParameterSet` or a params TOML; default configs/paper.toml).  ``starts``: the
    paper's start vector, then ``starts - 1`` log-normal perturbations of it (``seed``); the
    best optimum per damper is kept.  ``joint``: after the two stages, refit all eight
    parameters of each damper on its quasi-static test and every drop at once
    (``joint_iterations`` Levenberg-Marquardt iterations).  ``stages``: any of ``"qs"``,
    ``"drop"``, ``"validate"``.  ``window``: the Savitzky-Golay window (samples) of the drop
    strokes that drive the local damper model.  ``progress``: ``True`` prints a line per
    iteration on stderr, ``False`` nothing, or an object like :class:`Progress`.
    ``checkpoint_dir``: a folder where each finished stage (and the last Levenberg-Marquardt
    state) is saved; with ``resume=True`` saved stages are loaded instead of rerun (the caller
    makes sure they belong to this run: ``python -m lsdjax.fit`` fingerprints its options).
    ``offsets``: estimate every drop channel's transducer zero offset from its free fall
    (:func:`lsdjax.data.free_fall_offsets`) and subtract it before the stages (reported in
    ``nuisance``, report.md and params.toml ``[lsdjax.nuisances]``).  ``gains``: profile each
    leg's main-force transducer gain (``measured = gain * true``, shared by the drops) out of the
    drop stage, against the local model whose spring the quasi-static stage fixed, and divide it
    out of the main forces before the later stages (reported the same way; the aux-strut force
    gains are not estimated here, since the local model does not predict the aux force:
    :func:`lsdjax.diagnose` estimates them against the 3-DOF kinematics).  ``calibrate``: measure the
    local model's own bias (the filtered strokes that drive it) by rerunning the drop stage on a
    3-DOF simulation of the fitted sets with the recordings' noise, and divide it out of the
    discharge coefficients and gains (``calibration``; :func:`lsdjax.fit.local_model_bias`; not applied to
    the ``joint`` refit's values); ``True`` or ``"recorded"`` simulates each channel's noise model from the
    drops' free falls (pooled over the legs), ``"white"`` white noise at each series' level, ``False`` does
    not calibrate.

    Every option is checked before any work.  Raises :class:`lsdjax.LsdjaxError` (or its
    :class:`lsdjax.data.RecordingError`) on bad input and :class:`lsdjax.SolverError` when a
    simulation fails.
    """
    stage_list = check_options(stages=stages, starts=starts, seed=seed, window=window, joint=joint,
                               joint_iterations=joint_iterations)
    report = _progress(progress)
    data = as_dataset(dataset)
    chosen = parse_dampers(dampers, data.dampers())
    pset = as_parameter_set(config)
    base = pset.parameters("mean")
    for flag, value in (("offsets", offsets), ("gains", gains)):
        if not isinstance(value, bool):
            raise LsdjaxError(f"{flag} {value!r}: expected True or False")
    if not (isinstance(calibrate, bool) or calibrate in ("recorded", "white")):
        raise LsdjaxError(f"calibrate {calibrate!r}: expected True, False, 'recorded' or 'white'")
    calibration_noise = "white" if calibrate == "white" else "recorded"
    calibrate = calibrate is not False
    found_offsets = free_fall_offsets(data, float(base.vehicle.gravity_m_s2)) if offsets else []
    if found_offsets:
        data = remove_offsets(data, found_offsets)
    ck = check_folder(checkpoint_dir, "checkpoint_dir") if checkpoint_dir is not None else None
    timings = {}
    t_all = time.perf_counter()
    qs_d = [d for d in chosen if any(t.damper == d for t in data.quasi_static())] or chosen

    def stage_run(name, fn):
        batch = {"qs": qs_d, "joint": [d for d in chosen if d in qs_d]}.get(name, chosen)
        if name == "calibration":  # the drop stage rerun on the simulation, for the dampers it identified
            batch = [d for d in chosen if d in drop.params]
        on_iteration = lambda i, c: report(name, batch, i, c)
        if ck is None:
            t = time.perf_counter()
            res = fn(progress=on_iteration, checkpoint=None, resume=None)
            timings[f"{name} stage"] = time.perf_counter() - t
            return res
        done = ck / f"{name}.pkl"
        if resume and done.exists():
            report.message(f"{name} stage: loaded from checkpoint")
            return pickle.loads(done.read_bytes())
        lm = ck / f"{name}_lm.npz"
        state = dict(np.load(lm)) if (resume and lm.exists()) else None
        tmp = lm.with_suffix(".tmp.npz")
        t = time.perf_counter()
        res = fn(progress=on_iteration, checkpoint=lambda s: np.savez(tmp, **s) or os.replace(tmp, lm), resume=state)
        timings[f"{name} stage"] = time.perf_counter() - t
        part = done.with_name(done.name + ".tmp")
        part.write_bytes(pickle.dumps(res))
        os.replace(part, done)
        return res

    notes = []
    results = {}
    if "qs" in stage_list:
        qs = stage_run("qs", lambda **kw: qs_stage(data, chosen, base, starts=starts, seed=seed, **kw))
        results["qs"] = qs
    else:
        qs = _not_run(T.QS_NAMES, chosen, "quasi-static stage not run")
    drop = joint_res = None
    if "drop" in stage_list:
        drop = stage_run("drop", lambda **kw: drop_stage(data, chosen, base, qs, window=window, starts=starts, seed=seed,
                                                         gains=gains, **kw))
        results["drop"] = drop
    bias = None
    if calibrate and drop is not None and drop.params:
        bias = stage_run("calibration", lambda **kw: local_model_bias(data, chosen, base, qs, drop, window=window, gains=gains,
                                                                      seed=seed, noise=calibration_noise, **kw))
        drop = results["drop"] = calibrated(drop, bias)
    found_gains = gains_of(drop, data) if gains and drop is not None else []
    if found_gains:
        data = remove_gains(data, found_gains)
    if joint:
        joint_res = stage_run("joint", lambda **kw: joint_stage(data, chosen, base, qs, drop, window=window,
                                                                max_iterations=joint_iterations, **kw))
        results["joint"] = joint_res
    for stage in results.values():
        for d, why in stage.skipped.items():
            notes.append(f"damper {d}: {stage.stage} stage could not identify {', '.join(stage.names)}: {why}; "
                         "the start vector / other dampers' mean is used instead.")
        for d, ok in stage.converged.items():
            if not ok:
                notes.append(f"damper {d}: {stage.stage} stage did not converge in {stage.iterations} iterations.")
        if starts > 1:
            for d, k in stage.starts_reaching_best.items():
                notes.append(f"damper {d}, {stage.stage} stage: {k} of {starts} starts reached the best optimum.")
    if joint_res is not None:
        for d, r in joint_res.rrms.items():
            notes.append(f"damper {d}: joint refit of all 8 parameters, combined RRMS {100 * r['joint']:.3f} % "
                         f"(from {100 * joint_res.rrms_start[d]['joint']:.3f} % after the two stages); its values are the ones reported.")
    for d, errs in qs.std_error.items():
        for n, e in errs.items():
            v = qs.params[d][n]
            if e > 0.5 * abs(v):
                notes.append(f"damper {d}: {n} is not identifiable from the quasi-static test (standard error "
                             f"{e:.3g} against a value of {v:.3g}); it stays near its start value under the fit's weak prior.")
    sets, se, mean, std = combine(chosen, qs, drop, joint_res)
    corr = combined_correlations(chosen, qs, joint_res)
    validation, sims = {}, {}
    if "validate" in stage_list:
        t = time.perf_counter()
        validation, sims = validate(data, base, mean)
        timings["validate stage"] = time.perf_counter() - t
        for c, row in validation.items():
            for ch, v in row.items():
                if isinstance(v, str):
                    notes.append(f"condition {c}: {ch} was not recorded, so it is not validated.")
    if not data.drops():
        notes.append("no drop tests: the discharge coefficient is not identified and nothing is validated.")
    from .. import __version__

    options = {"dataset": str(data.path), "dampers": chosen, "stages": stage_list, "starts": starts, "seed": seed,
               "window": window, "joint": joint, "joint_iterations": joint_iterations, "offsets": offsets, "gains": gains,
               "calibrate": calibrate and calibration_noise}
    gains_run = gains and drop is not None
    nuisance = ({"offsets": found_offsets if offsets else None, "gains": found_gains if gains_run else None}
                if (offsets or gains_run) else None)
    notes += offset_notes(found_offsets) + gain_notes(found_gains, gains_run) + calibration_notes(bias, joint)
    parameters = ParameterSet(
        dampers={d: DamperParams(**sets[d]) for d in chosen}, mean=DamperParams(**mean),
        std_error={d: dict(se[d]) for d in chosen}, constants=pset.constants, vehicle=pset.vehicle, smoothing=pset.smoothing,
        extra={"source": f"lsdjax.fit {__version__} on {data.path}", "lsdjax": {"mean_std_dev": std, "fit": {
            "dataset": str(data.path), "dampers": chosen, "stages": stage_list, "starts": starts, "joint": joint,
            **({"calibration": calibration_toml(bias)} if bias is not None else {})},
            **({"correlation": {f"damper_{d}": c for d, c in corr.items()}} if corr else {}),
            **({"nuisances": nuisance_toml(nuisance["offsets"], nuisance["gains"])} if nuisance is not None else {})}},
    )
    rrms = {d: {label: r for s in results.values() for label, r in s.rrms.get(d, {}).items()} for d in chosen}
    timings["total"] = time.perf_counter() - t_all
    return Identification(parameters=parameters, std_errors={d: dict(se[d]) for d in chosen}, rrms=rrms, validation=validation,
                          stages=results, notes=notes, timings=timings, dampers=chosen, dataset=data, options=options,
                          simulations=sims, nuisance=nuisance, calibration=bias)


#: A discharge-coefficient bias factor further from 1 than this is reported as too large for one correction step.
CALIBRATION_LARGE = 0.05


def calibration_notes(bias: Optional[LocalModelBias], joint: bool) -> list[str]:
    """One sentence on the local model's bias divided out of the drop stage's estimates."""
    if bias is None or not bias.cd_factor:
        return []
    cd = ", ".join(f"{d}: {100 * (f - 1):+.2f} %" for d, f in sorted(bias.cd_factor.items()))
    g = ", ".join(f"{d}: {100 * (f - 1):+.2f} %" for d, f in sorted(bias.gain_factor.items()))
    how = ("the dampers' factors agree within their errors, so their weighted mean is used for all"
           if bias.pooled else "each damper's own factor is used")
    out = [f"local-model bias: on a 3-DOF simulation of the fitted sets with the recordings' noise levels the drop stage "
           f"found the discharge coefficient off by ({cd}) and the main-force gain by ({g}) (damper: bias; {how}); both "
           "were divided out of the reported values, and the simulation's standard errors added to theirs."]
    large = sorted(d for d, f in bias.cd_factor.items() if abs(f - 1) > CALIBRATION_LARGE)
    if large:
        out.append(f"local-model bias: for damper(s) {', '.join(map(str, large))} the bias exceeds "
                   f"{100 * CALIBRATION_LARGE:g} %, where one correction step is not enough (the bias changes along "
                   "the correction): the calibrated values remain biased; a wider --window lowers the bias.")
    if joint:
        out.append("the joint refit's values are not calibrated for the local model's bias.")
    return out


def calibration_toml(bias: LocalModelBias) -> dict:
    """``[lsdjax.fit.calibration]`` of params.toml: each damper's bias factors and their standard errors."""
    per_damper = {f"damper_{d}": {"cd_factor": float(bias.cd_factor[d]), "cd_factor_se": float(bias.cd_factor_se[d]),
                                  "gain_factor": float(bias.gain_factor[d]), "gain_factor_se": float(bias.gain_factor_se[d])}
                  for d in sorted(bias.cd_factor)}
    return {"seed": int(bias.seed), "pooled": bool(bias.pooled), **per_damper}


def offset_notes(offsets) -> list[str]:
    """One sentence on the transducer offsets found (those beyond three standard errors named)."""
    if not offsets:
        return []
    big = [o for o in offsets if o.significant]
    if not big:
        return [f"transducer offsets: {len(offsets)} drop series zeroed from their free fall; none differs from zero "
                "by more than three standard errors."]
    words = ", ".join(f"{o.test} {o.channel}{'' if o.leg is None else f' leg {o.leg}'} {o.value:.4g} +- {o.std_error:.2g}"
                      for o in big)
    return [f"transducer offsets: {len(big)} of {len(offsets)} drop series carry a zero offset beyond three standard "
            f"errors ({words}); each was subtracted before the fit (a sensor zero, not physics)."]


def nuisance_toml(offsets, gains=None) -> dict:
    """``[lsdjax.nuisances]`` of params.toml: one row per zeroed series and one per main-force gain (a list
    that is ``None``, not estimated, is left out)."""
    out = {"model": "measured = gain * true + offset (offset per drop series, from the free fall; gain per "
                    "main-force transducer, from the drop stage; 0 and 1 where not estimated)"}
    if offsets is not None:
        out["offsets"] = [{"test": o.test, "channel": o.channel, **({"leg": int(o.leg)} if o.leg is not None else {}),
                           "value": o.value, "std_error": o.std_error, "n_samples": o.n_samples} for o in offsets]
    if gains is not None:
        out["gains"] = [{"channel": g.channel, "leg": int(g.leg), "value": g.value, "std_error": g.std_error,
                         "tests": list(g.tests)} for g in gains]
    return out


#: A main-force gain whose standard error exceeds this is reported as not identified by the drops.
GAIN_IDENTIFIED_SE = 0.02


def gains_of(drop: StageResult, data: Dataset) -> list:
    """The drop stage's profiled main-force gains as :class:`lsdjax.data.Gain` (legs it identified)."""
    rows = getattr(drop, "nuisance", {})  # a checkpoint of an older version has none
    drops = sorted(data.drops(), key=lambda t: t.condition)
    out = []
    for d, row in sorted(rows.items()):
        if "main_force_gain" in row and d in drop.params:
            value, se = row["main_force_gain"]
            tests = tuple(t.id for t in drops if d in t.main_force_N and d in t.stroke_m)
            out.append(Gain("main_force_N", int(d), float(value), float(se), tests))
    return out


def gain_notes(gains, estimated: bool) -> list[str]:
    """Sentences on the main-force gains: those beyond three standard errors, those the drops cannot pin,
    those at a bound, and that the aux-strut force gains are not estimated here."""
    if not estimated:
        return []
    from ..nuisance import GAIN_BOUNDS

    notes = []
    big = [g for g in gains if g.significant]
    loose = [g for g in gains if g.std_error > GAIN_IDENTIFIED_SE]
    bound = [g for g in gains if min(abs(g.value - b) for b in GAIN_BOUNDS) < 1e-9]
    word = lambda g: f"leg {g.leg} {g.value:.4f} +- {g.std_error:.2g}"  # noqa: E731
    if big:
        notes.append(f"transducer gains: {len(big)} of {len(gains)} main-force transducers read off their calibration "
                     f"by more than three standard errors ({', '.join(word(g) for g in big)}); each was divided out of "
                     "its drops' main force before the later stages (a calibration, not physics).")
    elif gains:
        notes.append(f"transducer gains: {len(gains)} main-force gains estimated against the local damper model; none "
                     "differs from 1 by more than three standard errors.")
    if loose:
        notes.append(f"transducer gains: the drops do not pin {', '.join(word(g) for g in loose)} (standard error above "
                     f"{GAIN_IDENTIFIED_SE:g}): the gain trades against the discharge coefficient; rerun with gains=False "
                     "(--no-gains) if the transducer is known to be calibrated.")
    if bound:
        notes.append(f"transducer gains: {', '.join(word(g) for g in bound)} at the bound {GAIN_BOUNDS} of a "
                     "miscalibration: check the channel's unit and sign, not the physics.")
    notes.append("the aux-strut force gains are not estimated by the fit (the local damper model does not predict the aux "
                 "force); lsdjax.diagnose estimates them against the 3-DOF kinematics.")
    return notes
