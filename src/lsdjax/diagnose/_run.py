"""The diagnosis loop: baseline, locate, hypothesise, test, name and model.

Follow one campaign: :func:`lsdjax.fit.qs_stage` / ``drop_stage`` give each damper's
parameters (the baseline identification of ``lsdjax.fit``); :func:`._problem.drop_records`
stacks the drops with their noise levels; the baseline's 3-DOF residuals are *located*
(:mod:`._locate`); every candidate of the catalogue is fitted in one batched problem
(:mod:`._select`), scored by an information criterion and by held-out prediction; the winner
(if any is significant) is refitted with a second effect where one is not enough, and its
parameters, standard errors and the Table 6 RRMS before/after are reported.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable, Optional, Sequence

import jax
import numpy as np

from ..catalogue import CATALOGUE, Evidence
from .._heap import env_number, trim
from ..errors import LsdjaxError
from ..params import DamperParams
from . import _carry as C
from . import _locate as L
from ..nuisance import Nuisances
from . import _problem as P
from . import _select as S
from . import _beyond as B

DESIGN_POINTS = 12  # Halton points per multi-parameter candidate in the global stage, besides its physical starts
TOP_HELDOUT = 3  # candidates (best by delta BIC) whose held-out prediction is tested
COMBINE_IF_REDUCED_CHI2 = 1.3  # after the winner, look for a second effect when chi2/N is still above this


@dataclasses.dataclass
class Diagnosis:
    """What :func:`lsdjax.diagnose` found: ``finding`` (a catalogue effect, ``"a+b"`` for a pair, or ``"none"``), the
    candidates' ``ranking`` (baseline first), where the paper's model misses (``located``), the Table 6 RRMS before and
    after, the finding's values and standard errors, the improved model (``model``, a :class:`lsdjax.ParameterSet`),
    and ``unexplained``: the stage beyond the catalogue (a :class:`lsdjax.diagnose._beyond.Discovery`: every place's
    form, the first refitted, its held-out gains and ``text``; ``None`` when it did not run), with ``discovered``,
    ``rrms_discovered`` and ``residuals_discovered`` for a significant term; ``withdrawn``: the catalogue's finding
    when that term explains the recordings without it (the finding is then ``"none"``).  ``save(out_dir)`` writes
    the report."""

    finding: str
    ranking: list  # of _select.Score, baseline first
    located_before: object
    located_after: Optional[object]
    rrms_before: dict
    rrms_after: dict
    winner_values: dict
    winner_std_error: dict
    reduced_chi2: dict  # label -> chi2 / N
    n_residuals: int
    damper_sets: dict
    combination: Optional[list]
    notes: list
    timings: dict
    baseline_sets: dict
    residuals_before: list
    residuals_after: list
    failed: list
    unexplained: Optional[object] = None
    n_channel: dict = dataclasses.field(default_factory=dict)  # residual samples per channel
    heldout_by_channel: dict = dataclasses.field(default_factory=dict)  # 'c1->c2' -> label -> channel -> gain
    quasi_static_check: dict = dataclasses.field(default_factory=dict)  # a damper-side winner against the quasi-static tests
    dataset: object = dataclasses.field(default=None, repr=False)  # what was diagnosed (set by lsdjax.diagnose)
    effects: list = dataclasses.field(default_factory=list)  # the candidates tested
    parameter_set: object = dataclasses.field(default=None, repr=False)  # the fixed parameters (configs/paper.toml)
    nuisances: dict = dataclasses.field(default_factory=dict)  # "baseline"/"model" -> _problem.nuisance_rows
    noise: dict = dataclasses.field(default_factory=dict)  # "channel leg N" -> lsdjax.data.ChannelNoise.to_dict()
    nuisance_model: str = ""  # in words: what was profiled
    explained: dict = dataclasses.field(default_factory=dict)  # how much of the baseline's excess the finding removes (:func:`explained`)
    rrms_discovered: dict = dataclasses.field(default_factory=dict)  # Table 6 RRMS with the term found beyond the catalogue
    residuals_discovered: list = dataclasses.field(default_factory=list)  # its ChannelResiduals (overlays)
    withdrawn: dict = dataclasses.field(default_factory=dict)  # the catalogue's finding, withdrawn for the term (:func:`withdrawal`)

    @property
    def discovered(self) -> dict:
        """The term found beyond the catalogue as ``params.toml`` carries it (``{place: {...}}``), empty when none
        is significant (:meth:`._beyond.Discovery.params_table`)."""
        return self.unexplained.params_table() if self.unexplained is not None else {}

    @property
    def tentative(self) -> Optional[dict]:
        """A second effect the pair stage found but did not name because the pair still left chi2/N above
        :data:`PARTIAL_IF_REDUCED_CHI2` (its note's values: ``pair``, ``pair_reduced_chi2``, ...), or None."""
        if self.withdrawn:
            return None
        return next((dict(n.values) for n in self.notes if n.kind == "pair_tentative"), None)

    @property
    def partial(self) -> bool:
        """The finding leaves chi2/N above :data:`PARTIAL_IF_REDUCED_CHI2`: it explains part of the mismatch only."""
        return bool(self.explained.get("partial", False))

    @property
    def located(self):
        """Where the paper's model (the baseline) and the recordings disagree (:class:`._locate.Located`)."""
        return self.located_before

    @property
    def found_effects(self) -> dict:
        """effect -> {parameter: fitted value} of the finding (empty when it is ``"none"``), at the values refitted
        with a term found beyond the catalogue where one is significant."""
        found: dict = {}
        refit = self.unexplained.free_values if self.discovered else {}
        for key, v in self.winner_values.items():  # "name.parameter" (the Cd scale is folded into the sets)
            name, dot, par = key.partition(".")
            if dot:
                found.setdefault(name, {})[par] = float(refit.get(key, v))
        return found

    def _sets_as_parameter_set(self, sets: dict, extra: dict):
        from ..params import DamperParams, ParameterSet

        if self.parameter_set is None:
            raise LsdjaxError("this Diagnosis was not made by lsdjax.diagnose (no fixed parameters attached)")
        from .. import __version__

        pset = self.parameter_set
        where = self.dataset.path if self.dataset is not None else "an in-memory dataset"
        extra = {"source": f"lsdjax.diagnose {__version__} on {where}", **extra}
        names = list(next(iter(sets.values())))
        mean = {k: float(np.mean([v[k] for v in sets.values()])) for k in names}
        return ParameterSet(dampers={d: DamperParams(**v) for d, v in sets.items()}, mean=DamperParams(**mean), std_error={},
                            constants=pset.constants, vehicle=pset.vehicle, smoothing=pset.smoothing, extra=extra)

    @property
    def baseline(self):
        """The baseline's damper sets (the paper's model) as a :class:`lsdjax.ParameterSet`."""
        return self._sets_as_parameter_set(self.baseline_sets, {"lsdjax": {"diagnose": {"role": "baseline"},
                                                                           **self._nuisance_table("baseline")}})

    def _nuisance_table(self, which: str) -> dict:
        """``{"nuisances": ...}`` for params.toml's ``[lsdjax]``: the transducer offsets and gains profiled with
        ``which`` model ("baseline" or "model"), empty when none were."""
        rows = self.nuisances.get(which) or self.nuisances.get("baseline")
        return {"nuisances": {"model": self.nuisance_model, "rows": list(rows)}} if rows else {}

    @property
    def model(self):
        """The improved model as a :class:`lsdjax.ParameterSet`: the damper sets refitted with the found
        effect, the effect's fitted parameters in ``extra["lsdjax"]["effects"]`` and a term found beyond the
        catalogue in ``extra["lsdjax"]["discovered"]`` (what ``lsdjax.simulate --config`` simulates); the
        baseline's when nothing was found."""
        if self.finding == "none" and not self.discovered:
            return self.baseline
        diagnose = {"role": "improved", "effect": self.finding,
                    "effect_parameters": {k: float(v) for k, v in self.winner_values.items()}}
        extra = {"effects": self.found_effects, "diagnose": diagnose, **self._nuisance_table("model")}
        if self.discovered:
            extra["discovered"] = self.discovered
            diagnose["discovered_at"] = self.unexplained.place
        return self._sets_as_parameter_set(self.damper_sets, {"lsdjax": extra})

    def save(self, out_dir) -> list:
        """Write figures, diagnosis.toml, report.md, baseline_params.toml (and params.toml of the improved
        model when an effect was found) into ``out_dir``; returns the paths."""
        from pathlib import Path

        from ._report import write_outputs

        if self.dataset is None or self.parameter_set is None:
            raise LsdjaxError("this Diagnosis was not made by lsdjax.diagnose (no dataset attached)")
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        return write_outputs(out, self, dataset=self.dataset, data_dir=self.dataset.path, effects=self.effects,
                             pset=self.parameter_set)


def _residuals(records: P.DropRecords, model: dict, test_ids) -> list:
    """ChannelResiduals of one model against the records (per leg and the body acceleration)."""
    out = []
    t = records.time_s
    seen = P.seen_channels(model, records)  # the model as the transducers read it: offsets and gains applied
    for i, c in enumerate(records.conditions):
        tid = test_ids[c]
        for ch in P.LEG_CHANNELS:
            for j, leg in enumerate(records.legs):
                if records.weight[ch][i, j] > 0:
                    states = {"stroke_m": model["stroke_m"][i, j], "velocity_m_s": model["velocity_m_s"][i, j],
                              "main_force_N": model["main_force_N"][i, j], "p1_Pa": model["p1_Pa"][i, j],
                              "penetration_m": -model["yf_m"][i, j]}
                    out.append(L.ChannelResidual(tid, "drop", c, leg, ch, t, records.measured[ch][i, j], seen[ch][i, j], states,
                                                 noise=records.noise.get((ch, leg))))
        if records.weight["accel_m_s2"][i] > 0:
            out.append(L.ChannelResidual(tid, "drop", c, None, "accel_m_s2", t, records.measured["accel_m_s2"][i],
                                         seen["accel_m_s2"][i], noise=records.noise.get(("accel_m_s2", None)), states=
                                         {"stroke_m": model["stroke_m"][i].mean(axis=0),
                                          "velocity_m_s": model["velocity_m_s"][i].mean(axis=0),
                                          "main_force_N": model["main_force_N"][i].mean(axis=0)}))
    return out


def _qs_residuals(dataset, legs, base, sets) -> list:
    """The quasi-static tests against the baseline (so the map can say "drops only" or "quasi-static too")."""
    from ..fit import qs_curves

    out = []
    curves = qs_curves(dataset, [d for d in legs if any(t.damper == d for t in dataset.quasi_static())], base, sets)
    for t in dataset.quasi_static():
        if t.damper in curves:
            stroke, meas, model = curves[t.damper]
            v = np.gradient(stroke, t.time_s)
            out.append(L.ChannelResidual(t.id, "quasi_static", None, t.damper, "qs_force_N", t.time_s, meas, model,
                                         {"stroke_m": stroke, "velocity_m_s": v}))
    return out


def quasi_static_check(dataset, legs, base, sets, improved_sets, layout, fit, carried_chi2=None) -> dict:
    """A damper-side winner's prediction of the quasi-static tests (which it was not fitted to, unless carried).

    The quasi-static tests predicted by the paper's model with the baseline sets, and by the
    improved model (the improved sets, the winner's damper-side effects at their fitted values),
    as chi-square per sample under each record's noise (:func:`._locate.noise_rms`).  Only the
    effects the reduced quasi-static model evaluates change it (viscous friction, the wall's
    compliance: :meth:`lsdjax.systems.QuasiStatic.evaluates`); the others are left out, and with none
    left there is nothing to check.  For a candidate that carried the quasi-static tests along (``carried``,
    :mod:`._carry`) the improved sets hold its re-identified quasi-static parameters, so this is
    the re-identification at the winner's value; for the others the baseline's parameters,
    identified without the effect, stand.  ``carried_chi2``: candidate -> the quasi-static
    chi-square of that re-identification (:func:`._carry.exact_sets`, on the same sets): where the
    carried candidate is the winner's only damper-side effect it is the answer, not recomputed.
    Empty when there is nothing to check; ``chi2_per_sample_after`` is ``None`` where the improved
    model's quasi-static tests did not integrate.
    """
    from ..fit import qs_curves
    from ..systems import DamperModel, QuasiStatic

    values = layout.values(fit.theta)
    made = {c: CATALOGUE[c].make({p: float(v) for p, v in values[c].items()}) for c in fit.names if CATALOGUE[c].where == "damper"}
    # an effect the reduced quasi-static model does not evaluate leaves its prediction the paper's: nothing to check
    damper_side = [c for c, effect in made.items() if QuasiStatic.evaluates(effect)]
    tested = [d for d in legs if any(t.damper == d for t in dataset.quasi_static())]
    if not damper_side or not tested:
        return {}
    mods = tuple(made[c] for c in damper_side)

    def chi2(model, s):
        return chi2_per_sample([(meas, mod) for _, meas, mod in qs_curves(dataset, tested, base, s, model=model).values()])

    n_samples = int(sum(len(t.force_N) for t in dataset.quasi_static() if t.damper in tested))
    before = chi2(DamperModel(), sets)
    if carried_chi2 and list(carried_chi2) == damper_side:
        after = carried_chi2[damper_side[0]] / n_samples
    else:
        after = chi2(DamperModel(effects=DamperModel().effects + mods), improved_sets)
    after = float(after) if np.isfinite(after) else None  # None: the improved model's quasi-static tests did not integrate
    return {"effects": damper_side, "carried": [c.candidate for c in layout.carry if c.candidate in fit.names],
            "chi2_per_sample_before": before, "chi2_per_sample_after": after,
            "n_samples": n_samples}


def tilt_start(dataset, legs, gravity_m_s2: float):
    """The asymmetric_landing candidate's start hint (:meth:`lsdjax.catalogue.Candidate.hint`) as the loop
    applies it, ``{"asymmetric_landing.tilt_x_m": ..., "asymmetric_landing.tilt_y_m": ...}``, or ``None``
    (kept for its callers; the loop itself calls the hooks of whichever candidates it tests)."""
    hint = CATALOGUE["asymmetric_landing"].hint(Evidence(dataset.drops(), legs, gravity_m_s2, lambda: ()))
    return None if hint is None else {f"asymmetric_landing.{p}": v for p, v in hint.values.items()}


def accel_peaks(located) -> list:
    """The spectral peaks (Hz) of ``located``'s body-acceleration residuals that stand out above the noise
    (a significant residual with a significant spectral peak), in the located order: the evidence the
    candidates' start hints read (:class:`lsdjax.catalogue.Evidence`)."""
    return [c.spectrum.peak_hz for c in located.channels
            if c.channel == "accel_m_s2" and c.significant and c.spectrum.significant]


def apply_hints(names: Sequence[str], evidence: Evidence, notes: list) -> dict:
    """name -> the start values (``"name.parameter"`` keys) that each candidate's own hint gives from
    ``evidence`` (empty where it gives none); their notes appended to ``notes`` in ``names``' order."""
    out = {}
    for e in names:
        hint = CATALOGUE[e].hint(evidence)
        out[e] = {f"{e}.{k}": v for k, v in hint.values.items()} if hint else {}
        if hint:
            notes.append(hint.note)
    return out


GIVEN_QS_TOLERANCE = 0.1  # chi2 per quasi-static sample: --baseline sets this far above the campaign's own refit get a warning


def chi2_per_sample(pairs) -> float:
    """Chi-square per sample of ``(measured, model)`` records, each under its own noise estimate
    (:func:`._locate.noise_rms`)."""
    pairs = list(pairs)
    chi2 = sum(float(np.sum(((mod - meas) / max(L.noise_rms(meas), 1e-12)) ** 2)) for meas, mod in pairs)
    return chi2 / max(sum(len(meas) for meas, _ in pairs), 1)


def quasi_static_chi2(qs_res) -> float:
    """Chi-square per sample of the quasi-static tests (:func:`_qs_residuals`) under each record's noise."""
    return chi2_per_sample((r.measured, r.model) for r in qs_res)


def quasi_static_reference(sets: dict, carries) -> dict:
    """``sets`` with each damper's quasi-static parameters replaced by the carries' reference: this
    campaign's own refit of the paper's model at the candidates' neutral values (:attr:`._carry.Carry.neutral`;
    the discharge coefficients kept).  The carry moves the quasi-static parameters *relative* to that
    refit, so every member - the baseline too - starts from it, whatever the sets were: identified
    from the campaign (where the refit is where the quasi-static stage already stood) or given
    (``--baseline``).  Measured on given sets from another campaign, whose quasi-static chi2/N there
    was 188,110 against the campaign's own refit's 0.997 (wall compliance 7.74e-10 1/Pa, seed 13):
    shifted relative to *them*, the carry stiffened the liquid to 8.5 GPa, and the answer was
    wall_compliance+reynolds_discharge at 1.44e-9 1/Pa; from the refit, wall_compliance at
    7.70e-10 (benchmarks/RESULTS.md)."""
    out = {d: dict(v) for d, v in sets.items()}
    for c in carries:
        for d, vals in c.neutral.items():
            if d in out:
                out[d].update(vals)
    return out


PAIR_PARTNERS = 4  # screened candidates (best by the criterion) tried as the winner's second effect


def pair_partners(winner: tuple, ranking, effects: Sequence[str], matched: Sequence[str] = ()) -> tuple[list, list]:
    """The second effects the pair stage tries with ``winner``: the candidates that extend it (a second
    body mode, never screened alone), the best :data:`PAIR_PARTNERS` other screened candidates
    that did not fail (``ranking``: the screen's scores, baseline first), and any candidate the
    located evidence started (``matched``) that is not among them: a winner that leaves the
    misfit high is re-examined with the candidate whose signature the mismatch showed."""
    ext = [e for e in effects if CATALOGUE[e].extends and (CATALOGUE[e].extends,) == tuple(winner)]
    others = [s.names[0] for s in ranking[1:] if s.names != tuple(winner) and not s.failed][:PAIR_PARTNERS]
    others += [e for e in matched if e not in others and (e,) != tuple(winner) and e in effects and not CATALOGUE[e].extends]
    return ext, others


def _phases(dataset) -> dict:
    ph = {t.id: L.detect_quasi_static_phases(t.time_s, t.stroke_m) for t in dataset.quasi_static()}
    for t in dataset.drops():
        s = np.mean(list(t.stroke_m.values()), axis=0)
        f = np.mean(list(t.main_force_N.values()), axis=0) if t.main_force_N else None
        ph[t.id] = L.detect_phases(t.time_s, s, f)
    return ph


def baseline_sets(dataset, legs, base, progress=None, offsets: bool = True, gains: bool = True, with_errors: bool = False):
    """Each damper's parameters from the quasi-static and drop stages of ``lsdjax.fit``, on the drops
    zeroed from their free fall (:func:`lsdjax.data.free_fall_offsets`) unless ``offsets`` is false,
    with each leg's main-force gain profiled out of the drop stage unless ``gains`` is false (so the
    discharge coefficients do not absorb a miscalibrated transducer), and the drop stage's local-model
    bias divided out as ``lsdjax.fit`` does (:func:`lsdjax.fit.local_model_bias`): the 3-DOF model the
    diagnosis runs has no such bias, so an uncalibrated coefficient would be a model error of its own.
    ``with_errors``: return ``(sets, cd_errors)``, with each damper's discharge coefficient's standard error."""
    from ..data import free_fall_offsets, remove_offsets
    from ..fit import calibrated, combine, drop_stage, local_model_bias, qs_stage

    if offsets:
        dataset = remove_offsets(dataset, free_fall_offsets(dataset, float(base.vehicle.gravity_m_s2)))
    cb = (lambda st: (lambda i, c: progress(f"baseline {st}", i, c))) if progress else (lambda st: None)
    qs = qs_stage(dataset, legs, base, progress=cb("qs"))
    drop = drop_stage(dataset, legs, base, qs, progress=cb("drop"), gains=gains, start_rrms=False)
    if drop.params:
        drop = calibrated(drop, local_model_bias(dataset, legs, base, qs, drop, gains=gains, progress=cb("calibration")))
    sets, se, _, _ = combine(legs, qs, drop)
    if with_errors:
        return sets, {d: se[d]["discharge_coefficient"] for d in legs if "discharge_coefficient" in se.get(d, {})}
    return sets


MEMORY_BUDGET_GB = 1.5  # default resident set above which compiled programs are released between stages


def resident_gb() -> Optional[float]:
    """This process's resident set in GB (``VmRSS`` of ``/proc/self/status``), or ``None`` where that is not available."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return float(line.split()[1]) / 1.0e6  # kB
    except OSError:
        pass
    return None


def memory_budget_gb() -> float:
    """The resident set (GB) above which :func:`release_compiled` releases: ``$LSDJAX_MEMORY_BUDGET_GB`` or
    :data:`MEMORY_BUDGET_GB`."""
    return env_number("LSDJAX_MEMORY_BUDGET_GB", MEMORY_BUDGET_GB, float, "a number of GB")


def release_compiled() -> bool:
    """Drop JAX's in-memory compiled programs and traces between stages (``jax.clear_caches``) when the
    process's resident set is above :func:`memory_budget_gb`; returns whether it did.

    Each stage compiles programs of its own shapes (one drop condition, another layout); keeping
    every earlier stage's programs is what made a diagnosis's memory grow.  Below the budget they are
    kept, so a later stage or a second diagnosis in the same process reuses them without tracing
    again.  Called only when a persistent compilation cache is set (the command line sets one),
    which gives a released program a later stage needs back from disk instead of compiling it anew.
    Where the resident set cannot be read, it always releases."""
    if not jax.config.jax_compilation_cache_dir:
        return False
    rss = resident_gb()
    if rss is not None and rss <= memory_budget_gb():
        return False
    jax.clear_caches()
    trim()  # what the programs held goes back to the system, not only to the allocator
    return True


@dataclasses.dataclass(frozen=True)
class Note:
    """One thing the loop has to say, as data: its ``kind`` and the numbers of it (``values``).

    :func:`._report.word` turns it into the report's sentence; ``str(note)`` does the same.  Notes
    a candidate's own hook or the carry word themselves come as ``kind="said"`` with ``text``.
    """

    stage: str
    kind: str
    values: dict

    def __str__(self) -> str:
        from ._report import word

        return word(self)


@dataclasses.dataclass
class Loop:
    """What every stage reads and adds to: the campaign, the options, checkpointing, notes and timings."""

    dataset: object
    base: object
    effects: list
    legs: list
    max_iterations: int
    progress: Optional[Callable]
    message: Callable
    run: Callable  # stage_cache(name, fn)
    iterations: Optional[Callable]  # iterations(name) -> (checkpoint, resume), or None
    nuisances: object = Nuisances()  # lsdjax.nuisance.Nuisances: what the residuals profile out
    noise_model: str = "free fall"  # or "white" (_problem.drop_records)
    notes: list = dataclasses.field(default_factory=list)
    timings: dict = dataclasses.field(default_factory=dict)

    def note(self, stage: str, kind: str, **values):
        self.notes.append(Note(stage, kind, values))

    def said(self, stage: str, text: str):
        self.notes.append(Note(stage, "said", {"text": text}))

    def its(self, name: str):
        """(save after every iteration, the last saved state) of the batched fit ``name``; ``(None, None)`` unchecked."""
        return self.iterations(name) if self.iterations else (None, None)

    def fit_progress(self, stage: str):
        return (lambda i, c: self.progress(stage, i, c)) if self.progress else None

    def params_of(self, sets: dict) -> dict:
        return {d: self.base.replace(damper=DamperParams(**sets[d])) for d in self.legs}


@dataclasses.dataclass
class BaselineStage:
    """The paper's model identified on the campaign: each damper's set (the carries' reference where
    the quasi-static tests are carried along), the stacked drop records, the carries."""

    sets: dict
    params_by_leg: dict
    records: object
    carries: list
    errors: Optional[dict] = None  # damper -> {parameter: standard error} of given sets, propagated into the errors
    correlations: Optional[dict] = None  # damper -> {"names", "matrix"}: the given sets' correlation within a damper
    cd_errors: dict = dataclasses.field(default_factory=dict)  # damper -> standard error of its discharge coefficient


def baseline_stage(loop: Loop, given_sets: Optional[dict], given_errors: Optional[dict] = None,
                   given_correlations: Optional[dict] = None) -> BaselineStage:
    """Each damper's set: given (``--baseline``) or identified by the stages of ``lsdjax.fit``; then the
    quasi-static tests carried along for every candidate they see (:func:`._carry.profile`)."""
    t0 = time.perf_counter()
    dataset, legs, base = loop.dataset, loop.legs, loop.base
    if given_sets is not None:
        missing = [d for d in legs if d not in given_sets]
        if missing:
            from ..fit import FitError

            raise FitError(f"--baseline: the parameter file has no set for damper(s) {missing}, recorded in the drops")
        sets = {d: dict(given_sets[d]) for d in legs}
        cd_errors = {d: given_errors[d]["discharge_coefficient"] for d in legs
                     if given_errors and "discharge_coefficient" in given_errors.get(d, {})}
        loop.note("baseline", "baseline_given")
    else:
        found = loop.run("baseline", lambda: baseline_sets(dataset, legs, base, loop.progress, loop.nuisances.offsets,
                                                              loop.nuisances.gain_on("main_force_N"), with_errors=True))
        sets, cd_errors = found if isinstance(found, tuple) else (found, {})  # a checkpoint of an older version: sets alone
    loop.timings["baseline identification"] = time.perf_counter() - t0
    nuisances = loop.nuisances
    if nuisances.gains and not any(t.accel_m_s2 is not None for t in dataset.drops()):
        # without the body acceleration nothing but the damper's own parameters scales a force: a gain is not identifiable
        nuisances = dataclasses.replace(nuisances, gains=())
        loop.note("baseline", "gains_not_identifiable")
    records = P.drop_records(dataset, legs, nuisances, loop.noise_model)
    # the quasi-static tests carried along: a candidate they see re-identifies the quasi-static
    # parameters along its own parameter (else the baseline's sets, fitted without it, absorb it)
    t = time.perf_counter()
    carries = []
    for e in loop.effects:
        if CATALOGUE[e].quasi_static and dataset.quasi_static():
            cb = ((lambda k, i, c, e=e: loop.progress(f"quasi-static refit {e} {k + 1}/{C.CARRY_KNOTS}", i, c))
                  if loop.progress else None)
            carry = loop.run(f"carry.{e}", lambda e=e, cb=cb: C.profile(dataset, legs, base, sets, e, progress=cb))
            if carry is not None:
                carries.append(carry)
    if carries:
        loop.timings["quasi-static refits"] = time.perf_counter() - t
        if given_sets is not None:
            given, own = quasi_static_chi2(_qs_residuals(dataset, legs, base, sets)), carries[0].qs_chi2_knots[0] / carries[0].n_qs
            loop.note("baseline", "baseline_qs_replaced", given=given, own=own)
            if given - own > GIVEN_QS_TOLERANCE:
                loop.message(f"warning: the --baseline damper sets fit this campaign's quasi-static tests at chi2/N {given:.4g}, "
                             f"its own refit at {own:.4g}: they do not describe these dampers' quasi-static tests")
        sets = quasi_static_reference(sets, carries)
        for c in carries:
            loop.said("baseline", C.describe(c, sets))
    errors = {d: dict(given_errors[d]) for d in legs if d in given_errors} if given_sets is not None and given_errors else None
    corr = ({d: given_correlations[d] for d in legs if d in given_correlations} or None) if errors and given_correlations else None
    return BaselineStage(sets, loop.params_of(sets), records, carries, errors, corr, cd_errors)


@dataclasses.dataclass
class LocateStage:
    """The baseline's mismatch located, and every member's start: the batched problem's layout and data."""

    layout: object
    screened: list
    members: list
    width: int
    data: object
    test_ids: dict
    phases: dict
    qs_residuals: list
    located: object
    starts: list
    matched: list = dataclasses.field(default_factory=list)  # candidates the located evidence started


def locate_stage(loop: Loop, b: BaselineStage) -> LocateStage:
    """Locate the baseline's mismatch; start every member from the common discharge-coefficient scale,
    one-parameter candidates from a batched scan of their parameter, and any candidate from its own
    start hint (:meth:`lsdjax.catalogue.Candidate.hint`)."""
    t = time.perf_counter()
    dataset, legs, base, effects = loop.dataset, loop.legs, loop.base, loop.effects
    layout = P.Layout.of(effects, carry=b.carries)
    # a candidate that extends another (a second body mode) is not screened alone: the pair stage tries it with that one
    screened = [e for e in effects if not CATALOGUE[e].extends]
    members = [()] + [(e,) for e in screened]
    width = layout.width_of(members)
    data = P.make_data(b.records, b.params_by_leg, b.carries)
    test_ids = {t_.condition: t_.id for t_ in dataset.drops()}
    phases = _phases(dataset)
    u_start = S.members_arrays(layout, members, width)[1]
    start_model, _ = S.evaluate(layout, list(zip(members, u_start)), data, width)  # the fits' compiled model
    qs_res = _qs_residuals(dataset, legs, base, b.sets)
    located = L.locate(_residuals(b.records, start_model[0], test_ids) + qs_res, phases)
    # the common Cd scale first (one batched evaluation, same compiled function): every member starts
    # from it, so no candidate's fit begins by compensating a Cd offset the baseline itself removes
    grid = np.linspace(0.97, 1.06, max(len(members), 3))  # at least the three points of the parabola below
    lo, hi = P.CD_SCALE_BOUNDS
    grid_rows = [((), np.concatenate([[P.to_unconstrained(g, lo, hi, True)], np.zeros(width - 1)])) for g in grid]
    chi = S.chi2_total(*S.evaluate(layout, grid_rows, data, width), b.records)
    i = int(np.clip(np.argmin(chi), 1, len(grid) - 2))
    a, b_, _ = np.polyfit(grid[i - 1:i + 2], chi[i - 1:i + 2], 2)
    cd0 = float(np.clip(-b_ / (2 * a) if a > 0 else grid[i], grid[0], grid[-1]))
    starts = [{"cd_scale": cd0} for _ in members]
    loop.note("locate", "cd_scale", cd_scale=cd0)
    # one-parameter candidates: the best of a few values of the parameter (batched, same compiled model)
    t_scan = time.perf_counter()
    scanned = S.scan_starts(layout, screened, data, b.records, width, cd0)
    loop.timings["start scan"] = time.perf_counter() - t_scan
    for e, (x, c, c0) in scanned.items():
        starts[members.index((e,))][f"{e}.{CATALOGUE[e].fit[0]}"] = x
    if scanned:
        loop.note("locate", "scan", entries=[(e, CATALOGUE[e].fit[0], x, c0, c) for e, (x, c, c0) in scanned.items()])
    # the candidates' own start hints from what is located (a body mode's spectral peak, a tilt from the
    # touchdown times), in the catalogue's order so the notes read the same whatever the order of effects
    evidence = Evidence(dataset.drops(), legs, float(base.vehicle.gravity_m_s2), lambda: accel_peaks(located))
    hints = _hints(loop, "locate", [c for c in CATALOGUE if c in screened], evidence)
    for e, hinted in hints.items():
        starts[members.index((e,))].update(hinted)
    # multi-parameter candidates: a coarse design over their ranges and their own physical starts, batched
    t_design = time.perf_counter()
    multi = [e for e in screened if len(CATALOGUE[e].fit) > 1]
    designs = {e: CATALOGUE[e].design(DESIGN_POINTS, evidence) for e in multi}
    designed = S.design_starts(layout, designs, data, b.records, width, {e: starts[members.index((e,))] for e in multi})
    loop.timings["global stage"] = time.perf_counter() - t_design
    for e, (vals, c, c0) in designed.items():
        starts[members.index((e,))].update({f"{e}.{p}": x for p, x in vals.items()})
    if designed:
        loop.note("locate", "design", points={e: len(v) for e, v in designs.items()},
                  entries=[(e, vals, c0, c) for e, (vals, c, c0) in designed.items()])
    # the candidates the located evidence pointed at (a hint or a physical start): reported if they end at neutral
    matched = [e for e in screened if hints.get(e) or len(designs.get(e, ())) > DESIGN_POINTS]
    loop.timings["locate"] = time.perf_counter() - t - loop.timings["start scan"] - loop.timings["global stage"]
    return LocateStage(layout, screened, members, width, data, test_ids, phases, qs_res, located, starts, matched)


def _hints(loop: Loop, stage: str, names: Sequence[str], evidence: Evidence) -> dict:
    words: list = []
    out = apply_hints(names, evidence, words)
    for text in words:
        loop.said(stage, text)
    return out


@dataclasses.dataclass
class ScreenStage:
    """Every member (the baseline and each screened candidate) fitted at once, and the few best by the criterion."""

    fits: list
    models: list
    chi2_channels: list
    top: list


def screen_stage(loop: Loop, b: BaselineStage, loc: LocateStage) -> ScreenStage:
    """One batched Levenberg-Marquardt fit of every member on all drops (:func:`._select.fit_members`)."""
    t = time.perf_counter()
    ck, state = loop.its("screen")
    fits = loop.run("screen", lambda: S.fit_members(loc.layout, loc.members, loc.data, width=loc.width, starts=loc.starts,
                                                    max_iterations=loop.max_iterations, tol=S.RANK_TOL,
                                                    progress=loop.fit_progress("screen"), checkpoint=ck, resume=state))
    loop.timings["screening fit"] = time.perf_counter() - t
    models, _ = S.channels(loc.layout, fits, loc.data, loc.width)
    chi_ch = [S.chi2_of(m, b.records) for m in models]
    prelim = S.score(fits, b.records.n_residuals, {}, chi_ch, loc.layout, b.records.n_channel)
    top = [s.names for s in prelim[1:] if np.isfinite(s.delta_bic) and s.delta_bic < -S.BIC_THRESHOLD][:TOP_HELDOUT]
    return ScreenStage(fits, models, chi_ch, top)


def _note_spoilers(loop: Loop, stage: str, scores) -> None:
    """A note for every member of ``scores`` (its reference first) that passes the criterion but spoils a channel."""
    for s in scores[1:]:
        if s.spoils and s.delta_bic < -S.BIC_THRESHOLD:
            loop.note(stage, "spoils", label=s.label, channels=list(s.spoils), delta_bic=s.delta_bic,
                      before={ch: scores[0].chi2_channels[ch] for ch in s.spoils}, after={ch: s.chi2_channels[ch] for ch in s.spoils})


@dataclasses.dataclass
class HeldoutStage:
    """The best few members' held-out prediction, the ranking it completes, and the single winner (or ``None``)."""

    heldout: dict
    heldout_channels: dict
    ranking: list
    failed: list
    winner: Optional[object]
    fits_by_condition: dict = dataclasses.field(default_factory=dict)  # member names -> {condition: its fit there alone}
    layout: Optional[object] = None  # the layout and batch width of those fits (the screen's cut to the members tested)
    width: int = 0


def heldout_stage(loop: Loop, b: BaselineStage, loc: LocateStage, scr: ScreenStage) -> HeldoutStage:
    """Fit the best few on one drop condition and predict the other (:func:`._select.heldout_chi2`), then rank.
    The fits run in the screen's layout cut to those few (:meth:`._problem.Layout.restricted`), at the width they
    need: the whole catalogue's model and its widest member would cost every iteration more."""
    t = time.perf_counter()
    heldout, heldout_channels, by_condition = {}, {}, {}
    lay_h, w_h = loc.layout, loc.width
    if scr.top:
        sub = [()] + scr.top
        lay_h = loc.layout.restricted(sub)
        w_h = lay_h.width_of(sub)
        sub_starts = [loc.layout.starts_of(scr.fits[loc.members.index(m)].theta, m) for m in sub]
        chi2_by_key, fits = loop.run("heldout.fits", lambda: S.heldout_chi2(
            lay_h, sub, b.records, b.params_by_leg, w_h, progress=loop.progress, starts=sub_starts,
            max_iterations=loop.max_iterations, iterations=loop.iterations, carries=b.carries, with_fits=True))
        by_condition = {m: {c: fits[c][j] for c in fits} for j, m in enumerate(sub)}
        gains, per_channel = S.heldout_gains(chi2_by_key)
        for key, rows in per_channel.items():
            heldout_channels[key] = {"+".join(m) or "baseline": row for m, row in zip(sub, rows)}
        for key, g in gains.items():
            full = np.full(len(loc.members), np.nan)
            for j, m in enumerate(sub):
                full[loc.members.index(m)] = g[j]
            heldout[key] = full
    loop.timings["held-out fits"] = time.perf_counter() - t
    ranking = S.score(scr.fits, b.records.n_residuals, heldout, scr.chi2_channels, loc.layout, b.records.n_channel)
    failed = [s.label for s in ranking if s.failed]
    _note_spoilers(loop, "heldout", ranking)
    for s in ranking[1:]:
        if len(s.names) == 1 and s.names[0] in loc.matched and (s.negligible or not s.delta_bic < -S.BIC_THRESHOLD):
            loop.note("heldout", "matched_not_fitted", label=s.label, delta_bic=s.delta_bic, negligible=bool(s.negligible),
                      values={k: v for k, v in s.values.items() if k != "cd_scale"})
    winner = next((s for s in ranking[1:] if s.significant), None)
    return HeldoutStage(heldout, heldout_channels, ranking, failed, winner, by_condition, lay_h, w_h)


@dataclasses.dataclass
class PairStage:
    """The answer after the pair stage: its score, fit, compiled width and channels (``None`` without a winner),
    and the layout its fit is in."""

    winner: Optional[object]
    best_fit: object
    width: int
    model: Optional[dict]
    combination: Optional[list]
    layout: object


def pair_stage(loop: Loop, b: BaselineStage, loc: LocateStage, scr: ScreenStage, held: HeldoutStage) -> PairStage:
    """Where the winner leaves chi2/N above :data:`COMBINE_IF_REDUCED_CHI2`, fit it with each second effect
    (its extensions and the best other screened candidates) and keep a pair the criterion prefers and the
    held-out test reproduces, unless the pair itself still leaves chi2/N above
    :data:`PARTIAL_IF_REDUCED_CHI2`: such a pair is only noted as tentative (``pair_tentative``) and the
    winner stands alone."""
    n = b.records.n_residuals
    winner = held.winner
    if winner is None:
        return PairStage(None, scr.fits[0], loc.width, None, None, loc.layout)
    best_fit = scr.fits[loc.members.index(winner.names)]
    model = scr.models[loc.members.index(best_fit.names)]
    red = best_fit.chi2 / n
    ext, others = pair_partners(winner.names, held.ranking, loop.effects, loc.matched)
    if not (red > COMBINE_IF_REDUCED_CHI2 and (ext or others)):
        return PairStage(winner, best_fit, loc.width, model, None, loc.layout)
    t = time.perf_counter()
    pairs = [winner.names] + [winner.names + (o,) for o in ext + others]
    layout = loc.layout.restricted(pairs)  # the pairs' fits in a layout of their candidates only
    w2 = layout.width_of(pairs)
    ws = loc.layout.starts_of(best_fit.theta, winner.names)
    ck, state = loop.its("pairs")
    # each pair starts from the winner's fit and the second effect's own screening fit; an
    # extension (never screened) from its catalogue start, or its own hint from the winner's residuals
    own = {o: loc.layout.starts_of(scr.fits[loc.members.index((o,))].theta, (o,), cd_scale=False) for o in others}
    # a candidate the evidence matched whose screening fit ended at neutral starts again from its physical start
    for o in others:
        if o in loc.matched and CATALOGUE[o].is_negligible({p: own[o][f"{o}.{p}"] for p in CATALOGUE[o].fit}):
            own[o] = {k: v for k, v in loc.starts[loc.members.index((o,))].items() if k != "cd_scale"}
            loop.note("pairs", "reexamined", label=o, winner=winner.label, reduced_chi2=red)
    winner_model = scr.models[loc.members.index(winner.names)]
    evidence = Evidence(loop.dataset.drops(), loop.legs, float(loop.base.vehicle.gravity_m_s2),
                        lambda: accel_peaks(L.locate(_residuals(b.records, winner_model, loc.test_ids), loc.phases)))
    own.update(_hints(loop, "pairs", ext, evidence))
    pair_starts = [ws] + [{**ws, **own[o]} for o in ext + others]
    pfits = loop.run("pairs", lambda: S.fit_members(layout, pairs, loc.data, width=w2, starts=pair_starts,
                                                    max_iterations=loop.max_iterations, tol=S.RANK_TOL,
                                                    progress=loop.fit_progress("pairs"), checkpoint=ck, resume=state))
    pair_models, _ = S.channels(layout, pfits, loc.data, w2)
    pscore = S.score(pfits, n, {}, [S.chi2_of(m, b.records) for m in pair_models], layout, b.records.n_channel)
    for s in pscore[1:]:
        if s.negligible and s.delta_bic < -S.BIC_THRESHOLD:
            loop.note("pairs", "pair_negligible", pair=s.label, small=list(s.negligible), delta_bic=s.delta_bic)
    # a pair takes the held-out test too (fit on one drop condition, predict the other), against the winner alone
    _note_spoilers(loop, "pairs", pscore)
    passing = [s for s in pscore[1:] if s.delta_bic < -S.BIC_THRESHOLD and not s.negligible and not s.spoils][:2]
    second = None
    if passing and len(b.records.conditions) > 1:
        sub = [winner.names] + [s.names for s in passing]
        sub_starts = [layout.starts_of(pfits[pairs.index(m)].theta, m) for m in sub]
        its = (lambda name: loop.iterations(f"pairs.{name}")) if loop.iterations else None
        chi2_by_key = loop.run("pairs.heldout", lambda: S.heldout_chi2(
            layout, sub, b.records, b.params_by_leg, w2, progress=loop.progress, starts=sub_starts,
            max_iterations=loop.max_iterations, iterations=its, carries=b.carries))
        gains, _ = S.heldout_gains(chi2_by_key)
        for j, s in enumerate(passing, 1):
            s.heldout_gain = {key: float(g[j]) for key, g in gains.items()}
            if s.heldout_gain and all(g > S.HELDOUT_MIN_GAIN for g in s.heldout_gain.values()):
                second = s
                break
            loop.note("pairs", "pair_not_reproducible", pair=s.label, delta_bic=s.delta_bic, gains=s.heldout_gain)
    elif passing:
        second = passing[0]
    loop.timings["pair fits"] = time.perf_counter() - t
    if second is None:
        return PairStage(winner, best_fit, loc.width, model, pscore, loc.layout)
    pair_red = pfits[pairs.index(second.names)].chi2 / n
    if pair_red > PARTIAL_IF_REDUCED_CHI2:
        # a pair that still leaves a partial fit is not asserted: its second effect may stand in for the first's
        # form error (a flexible partner lowers any large systematic misfit, reproducibly) rather than be physics
        loop.note("pairs", "pair_tentative", reduced_chi2=red, single=winner.label, pair=second.label,
                  pair_reduced_chi2=pair_red, limit=PARTIAL_IF_REDUCED_CHI2, delta_bic=second.delta_bic,
                  gains=second.heldout_gain)
        return PairStage(winner, best_fit, loc.width, model, pscore, loc.layout)
    loop.note("pairs", "pair", reduced_chi2=red, single=winner.label, pair=second.label, delta_bic=second.delta_bic)
    return PairStage(second, pfits[pairs.index(second.names)], w2, pair_models[pairs.index(second.names)], pscore, layout)


@dataclasses.dataclass
class NameStage:
    """The answer's fit, polished, with its values and standard errors (``"candidate.parameter"`` keys)."""

    layout: object
    width: int
    best_fit: object
    model: Optional[dict]
    values: dict
    std_error: dict


def parameter_names(layout, legs) -> list[str]:
    """The report's name of each entry of ``layout``'s full parameter vector: ``"cd_scale"``, ``"effect.parameter"``,
    then ``"cd_factor_damper_D"`` for the legs after the first whose discharge coefficient has a factor of its own."""
    return (["cd_scale"] + [f"{c}.{p}" for c, p in layout.entries]
            + [f"cd_factor_damper_{d}" for d in legs[1:1 + layout.leg_cd]])


def name_stage(loop: Loop, b: BaselineStage, loc: LocateStage, pair: PairStage, polish: bool,
               held: Optional[HeldoutStage] = None) -> NameStage:
    """Refit the answer with each damper's discharge coefficient free relative to the first's (``polish``),
    then its values and standard errors; each of the effect's errors is widened by the scale factor of its
    fits on each drop condition and damper alone where they disagree beyond their errors
    (:func:`._select.unit_scale_factors`, started from the held-out stage's fits in ``held``)."""
    layout, width, best_fit, model = pair.layout, pair.width, pair.best_fit, pair.model
    se, values = {}, {}
    if pair.winner is None:
        return NameStage(layout, width, best_fit, model, values, se)
    n, legs = b.records.n_residuals, loop.legs
    if polish and len(legs) > 1:
        # the winner alone, with each leg's discharge coefficient free relative to the first's: the
        # baseline's per-damper Cd errors otherwise pass into the effect's parameters (docs/diagnose.md)
        t = time.perf_counter()
        lay_w = layout.restricted([best_fit.names], leg_cd=len(legs) - 1)
        w_w = lay_w.width_of([best_fit.names])
        start = layout.starts_of(best_fit.theta, best_fit.names)
        ck, state = loop.its("polish")
        pol = loop.run("polish", lambda: S.fit_members(lay_w, [best_fit.names], loc.data, width=w_w, starts=[start],
                                                       max_iterations=loop.max_iterations,
                                                       progress=loop.fit_progress("polish"), checkpoint=ck, resume=state))[0]
        loop.timings["polishing fit"] = time.perf_counter() - t
        if not pol.failed and pol.chi2 < best_fit.chi2:
            loop.note("name", "polished", damper=legs[0], before=best_fit.chi2 / n, after=pol.chi2 / n)
            layout, width, best_fit = lay_w, w_w, pol
            model = S.channels(layout, [pol], loc.data, width)[0][0]
        else:
            loop.note("name", "polish_no_gain")
    t = time.perf_counter()
    se_idx, s2, propagated = loop.run("errors", lambda: S.standard_errors(
        layout, best_fit, loc.data, b.records, width,
        baseline=(b.params_by_leg, b.errors, b.correlations) if b.errors else None))
    names = parameter_names(layout, legs)
    for i, e in se_idx.items():
        if i < len(names):
            values[names[i]] = float(best_fit.theta[i])
            se[names[i]] = e
    loop.timings["standard errors"] = time.perf_counter() - t
    loop.note("name", "standard_errors", reduced_chi2=s2, propagated=propagated, correlated=bool(propagated and b.correlations))
    fits = held.fits_by_condition.get(pair.best_fit.names) if held is not None else None
    if fits:
        t = time.perf_counter()
        factors = loop.run("units", lambda: S.unit_scale_factors(
            held.layout, fits, b.records, b.params_by_leg, held.width, b.carries, loop.max_iterations))
        unit_names = parameter_names(held.layout, legs)
        widened = {}
        for i, row in factors.items():
            name = unit_names[i]
            if name in se and row["factor"] > 1.0:
                se[name] *= row["factor"]
                widened[name] = row
        loop.timings["unit consistency"] = time.perf_counter() - t
        if widened:
            loop.note("name", "units_disagree", widened=widened)
    return NameStage(layout, width, best_fit, model, values, se)


@dataclasses.dataclass
class ModelStage:
    """The improved model: its damper sets (the found Cd scales, the carried quasi-static parameters at the
    found value), where it still disagrees, the learned term, the quasi-static check, and ``withdrawn``: the
    catalogue's finding when the term found beyond it explains the recordings without it (:func:`withdrawal`)."""

    damper_sets: dict
    located: Optional[object]
    unexplained: Optional[object]
    quasi_static_check: dict
    withdrawn: dict = dataclasses.field(default_factory=dict)


def joint_values(values: dict, errors: dict, discovery, legs) -> tuple[dict, dict]:
    """The finding's ``values`` and ``errors`` (``"cd_scale"``, ``"effect.parameter"``, ``"cd_factor_damper_D"`` keys)
    replaced by those ``discovery`` refitted jointly with its term (:attr:`._beyond.Discovery.free_values` and
    ``free_errors``, whose damper factors are ``"cd_factor.K"`` for the K-th leg); keys it did not refit keep theirs."""
    def key(name: str) -> str:
        if name.startswith("cd_factor."):
            return f"cd_factor_damper_{legs[int(name.split('.')[1]) - 1]}"
        return name

    out, err = dict(values), dict(errors)
    for name, v in discovery.free_values.items():
        if key(name) in values:
            out[key(name)] = float(v)
            err[key(name)] = float(discovery.free_errors.get(name, math.nan))
    return out, err


def withdrawal(finding: str, k_finding: int, with_term, alone, n: int) -> dict:
    """Whether the catalogue's ``finding`` (``k_finding``: its effects' own parameters) is still needed beside
    a term found beyond the catalogue.

    ``with_term``: the significant discovery on top of the finding; ``alone``: the same place's
    discovery on the paper's model, with the same discharge coefficients free.  The finding stays if the term
    alone needs a library term the form beside the finding did not (it then stands in for the named effect, and
    a named effect is the better answer), or if, beside the term, the finding lowers the criterion
    (``chi2 + k ln N``) by more than the catalogue's :data:`._select.BIC_THRESHOLD`; else, when the term alone
    is significant, it is withdrawn: the term explains what it was named for.  Returns
    ``{"finding", "delta_bic", "bic_with", "bic_alone", "place"}`` when withdrawn, else ``{}``."""
    if alone is None or not alone.significant or alone.place is None:
        return {}
    if alone.place != with_term.place or not set(alone.terms) <= set(with_term.terms):
        return {}
    ln_n = float(np.log(n))
    # the parameters both share (the Cd scale, the dampers' Cd factors) cancel
    bic_with = with_term.chi2_after + (k_finding + len(with_term.terms)) * ln_n
    bic_alone = alone.chi2_after + len(alone.terms) * ln_n
    delta = bic_with - bic_alone  # what the finding changes beside the term (negative: it helps)
    if delta < -S.BIC_THRESHOLD:
        return {}
    return {"finding": finding, "delta_bic": float(delta), "bic_with": float(bic_with), "bic_alone": float(bic_alone),
            "place": alone.place}


def model_stage(loop: Loop, b: BaselineStage, loc: LocateStage, pair: PairStage, nm: NameStage, learn: str,
                learn_steps: int) -> ModelStage:
    """Locate the improved model's mismatch, fit a learned term where structure is left (``learn``), carry the
    found value into the damper sets, and check a damper-side answer against the quasi-static tests."""
    n, legs, dataset, base = b.records.n_residuals, loop.legs, loop.dataset, loop.base
    best_fit, layout = nm.best_fit, nm.layout
    located1 = (L.locate(_residuals(b.records, nm.model, loc.test_ids) + loc.qs_residuals, loc.phases)
                if nm.model is not None else None)
    unexplained = None
    if learn == "always" or (learn == "auto" and best_fit.chi2 / n > DISCOVER_IF_REDUCED_CHI2):
        t = time.perf_counter()
        unexplained = loop.run("beyond", lambda: B.discover(layout, best_fit, b.records, b.params_by_leg, carries=b.carries,
                                                            iterations=learn_steps, progress=loop.progress))
        loop.timings["beyond the catalogue"] = time.perf_counter() - t
        loop.note("model", "discovered", significant=bool(unexplained.significant), text=unexplained.text)
    withdrawn = {}
    if unexplained is not None and unexplained.significant and pair.winner is not None:
        # the finding re-examined: the same place's term on the paper's model alone
        t = time.perf_counter()
        layout0 = P.Layout.of([], leg_cd=layout.leg_cd)
        fit0 = S.MemberFit.paper(layout0)
        alone = loop.run("beyond alone", lambda: B.discover(layout0, fit0, b.records, b.params_by_leg, places=(unexplained.place,),
                                                            iterations=learn_steps, progress=loop.progress))
        loop.timings["beyond the catalogue, without the finding"] = time.perf_counter() - t
        k_finding = sum(len(CATALOGUE[c].fit) for c in best_fit.names)
        withdrawn = withdrawal(pair.winner.label, k_finding, unexplained, alone, n)
        loop.note("model", "finding_reexamined", finding=pair.winner.label, chi2_per_sample_with=unexplained.chi2_after / n,
                  chi2_per_sample_alone=alone.chi2_after / n, alone_significant=bool(alone.significant),
                  terms_with=list(unexplained.terms), terms_alone=list(alone.terms))
        if withdrawn:
            loop.note("model", "withdrawn", **withdrawn)
            unexplained, layout, best_fit = alone, layout0, fit0
    improved_sets = {d: dict(b.sets[d]) for d in legs}
    for d, scale in zip(legs, np.asarray(P.cd_scales(layout, best_fit.theta, len(legs), np))):
        improved_sets[d]["discharge_coefficient"] = b.sets[d]["discharge_coefficient"] * float(scale)
    carried_chi2 = {}
    for c in b.carries if not withdrawn else ():
        if c.candidate in best_fit.names:  # the improved model's quasi-static parameters: refitted at the winner's value
            v = float(best_fit.theta[layout.index(c.candidate, c.parameter)])
            improved_sets, carried_chi2[c.candidate] = C.exact_sets(c, dataset, base, improved_sets, v)
            loop.note("model", "carried_exact", candidate=c.candidate, value=v, chi2_per_sample=carried_chi2[c.candidate] / c.n_qs,
                      path_chi2_per_sample=(c.qs_chi2_knots[0] + c.qs_delta_chi2(v)) / c.n_qs)
    if unexplained is not None and unexplained.significant:
        # the term found beyond the catalogue was refitted with the discharge coefficients: the improved sets take those
        for d, scale in zip(legs, np.asarray(P.cd_scales(layout, unexplained.theta, len(legs), np))):
            improved_sets[d]["discharge_coefficient"] = b.sets[d]["discharge_coefficient"] * float(scale)
    qs_check = {}
    if pair.winner is not None and not withdrawn:
        t = time.perf_counter()
        qs_check = quasi_static_check(dataset, legs, base, b.sets, improved_sets, layout, best_fit, carried_chi2)
        if qs_check:
            loop.timings["quasi-static check"] = time.perf_counter() - t
            loop.note("model", "quasi_static_check", carried=bool(qs_check["carried"]),
                      before=qs_check["chi2_per_sample_before"], after=qs_check["chi2_per_sample_after"],
                      effects=list(qs_check["effects"]))
    return ModelStage(improved_sets, None if withdrawn else located1, unexplained, qs_check, withdrawn)


def diagnose_loop(dataset, base, effects: Sequence[str], *, progress: Optional[Callable] = None, message: Callable = print,
                  stage_cache: Optional[Callable] = None, max_iterations: int = 10, given_sets: Optional[dict] = None,
                  given_errors: Optional[dict] = None, given_correlations: Optional[dict] = None,
                  learn: str = "auto", learn_steps: int = B.GN_ITERATIONS, iterations: Optional[Callable] = None, polish: bool = True,
                  nuisances=None, noise_model: str = "free fall") -> Diagnosis:
    """Run the whole loop on ``dataset`` for the catalogue ``effects``: the stages above, in order.

    ``stage_cache(name, fn)`` (optional) runs ``fn()`` or returns its checkpointed result;
    ``iterations(name) -> (checkpoint, resume)`` (optional) checkpoints the batched fits between
    their iterations (every candidate's state at once: the candidates are fitted together), so
    an interrupted stage continues from its last iteration;
    ``polish``: refit the winner with each damper's discharge coefficient free (relative to the
    first damper's) before naming its values;
    ``given_sets`` (damper -> identified parameters, e.g. from an earlier ``lsdjax.fit``)
    replaces the baseline identification, and ``given_errors`` (damper -> {parameter: standard error})
    are its errors, propagated into the found parameters' (:func:`._select.standard_errors`) with their
    correlation within each damper, ``given_correlations`` (damper -> ``{"names", "matrix"}``, as
    ``lsdjax.fit`` writes them), where given; ``nuisances`` (:class:`lsdjax.nuisance.Nuisances`, default
    offsets on every series and gains on the force transducers) and ``noise_model`` (``"free fall"``
    or ``"white"``) say how the residuals are formed (:func:`._problem.drop_records`); ``learn``: ``"auto"`` looks beyond the catalogue
    (:func:`._beyond.discover`, at most ``learn_steps`` Gauss-Newton iterations per place) when the best model still
    leaves ``chi2/N > DISCOVER_IF_REDUCED_CHI2``, ``"always"``, ``"never"``.
    """
    t0 = time.perf_counter()
    loop = Loop(dataset, base, list(effects), sorted({d for t in dataset.drops() for d in t.stroke_m}), max_iterations,
                progress, message, stage_cache or (lambda name, fn: fn()), iterations,
                Nuisances() if nuisances is None else nuisances, noise_model)
    b = baseline_stage(loop, given_sets, given_errors, given_correlations)
    release_compiled()
    loc = locate_stage(loop, b)
    scr = screen_stage(loop, b, loc)
    release_compiled()
    held = heldout_stage(loop, b, loc, scr)
    release_compiled()
    pair = pair_stage(loop, b, loc, scr, held)
    release_compiled()
    nm = name_stage(loop, b, loc, pair, polish, held)
    release_compiled()
    mod = model_stage(loop, b, loc, pair, nm, learn, learn_steps)
    records, n = b.records, b.records.n_residuals
    base_model = scr.models[0]
    if mod.withdrawn:  # the catalogue's finding withdrawn: the answer is the paper's model with the term beyond it
        pair = dataclasses.replace(pair, winner=None, combination=None)
        nm = dataclasses.replace(nm, model=None, values={}, std_error={})
    elif pair.winner is not None and mod.unexplained is not None and mod.unexplained.significant:
        # the finding kept beside the term: its values are those refitted jointly with the term (the improved model's)
        values, errors = joint_values(nm.values, nm.std_error, mod.unexplained, loop.legs)
        nm = dataclasses.replace(nm, values=values, std_error=errors)
        loop.note("model", "refitted_with_term", values=values)
    t = time.perf_counter()
    nuis_se = {"baseline": S.nuisance_errors(loc.layout, scr.fits[0], loc.data, records, loc.width, b.params_by_leg, b.cd_errors)}
    if nm.model is not None:
        nuis_se["model"] = S.nuisance_errors(nm.layout, nm.best_fit, loc.data, records, nm.width, b.params_by_leg, b.cd_errors)
    loop.timings["nuisance errors"] = time.perf_counter() - t
    loop.timings["total"] = time.perf_counter() - t0
    return Diagnosis(
        finding=pair.winner.label if pair.winner is not None else "none", ranking=held.ranking, located_before=loc.located,
        located_after=mod.located, rrms_before=S.rrms_table(base_model, records),
        rrms_after=S.rrms_table(nm.model, records) if nm.model is not None else {},
        winner_values=nm.values, winner_std_error=nm.std_error, reduced_chi2={s.label: s.chi2 / n for s in held.ranking},
        n_residuals=n, damper_sets=mod.damper_sets, combination=pair.combination, notes=loop.notes, timings=loop.timings,
        baseline_sets=b.sets, residuals_before=_residuals(records, base_model, loc.test_ids),
        residuals_after=_residuals(records, nm.model, loc.test_ids) if nm.model is not None else [],
        failed=held.failed, unexplained=mod.unexplained, heldout_by_channel=held.heldout_channels,
        quasi_static_check=mod.quasi_static_check,
        n_channel=records.n_channel,
        nuisances={"baseline": P.nuisance_rows(base_model, records, loc.test_ids, nuis_se["baseline"]),
                   **({"model": P.nuisance_rows(nm.model, records, loc.test_ids, nuis_se["model"])} if nm.model is not None else {})},
        noise={f"{ch}{'' if leg is None else f' leg {leg}'}": nm_.to_dict() for (ch, leg), nm_ in records.noise.items()},
        nuisance_model=records.nuisances.describe(),
        explained=explained(held.ranking[0].chi2, nm.best_fit.chi2 if pair.winner is not None else None, n),
        withdrawn=mod.withdrawn,
        **_discovered_outputs(mod.unexplained, records, loc.test_ids),
    )


def _discovered_outputs(unexplained, records, test_ids) -> dict:
    """The Table 6 RRMS and the residuals of the model with a significant term found beyond the catalogue."""
    if unexplained is None or not unexplained.significant or unexplained.model is None:
        return {}
    return {"rrms_discovered": S.rrms_table(unexplained.model, records),
            "residuals_discovered": _residuals(records, unexplained.model, test_ids)}


PARTIAL_IF_REDUCED_CHI2 = 2.0  # a finding that leaves the residuals above the noise by as much as the noise itself is partial


def explained(chi2_baseline: float, chi2_finding: Optional[float], n: int) -> dict:
    """What a finding explains: chi2/N before and after, the fraction of the baseline's excess over the noise
    (``chi2/N - 1``) it removes, and ``partial`` when it leaves chi2/N above :data:`PARTIAL_IF_REDUCED_CHI2`
    (what remains is as large as the noise or larger, so part of the mismatch is still unexplained).
    Empty when nothing was found."""
    if chi2_finding is None:
        return {}
    before, after = chi2_baseline / n, chi2_finding / n
    excess = before - 1.0
    frac = (before - after) / excess if excess > 0 else float("nan")
    return {"chi2_per_sample_before": float(before), "chi2_per_sample_after": float(after),
            "explained_fraction": float(frac), "partial": bool(after > PARTIAL_IF_REDUCED_CHI2)}


# ----------------------------------------------------------------------------- beyond the catalogue
DISCOVER_IF_REDUCED_CHI2 = 1.15  # the best model's chi2/N above this: look for unexplained structure
