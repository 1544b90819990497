"""``lsdjax.diagnose``: find the physics the paper's model is missing, as one call.

Checks the options, loads what was given as paths, runs the loop of :mod:`._run` (baseline
identification, locate, screen every candidate, held-out test, pairs, polish, beyond the catalogue)
and returns its :class:`~._run.Diagnosis`, which knows how to save itself.
``python -m lsdjax.diagnose`` is a thin face over this function.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from .._heap import limit_arenas
from ..catalogue import CATALOGUE, parse_effects
from ..errors import LsdjaxError, check_folder
from ..params import IDENTIFIED, ParameterSet
from ._beyond import GN_ITERATIONS
from ._run import Diagnosis, diagnose_loop, memory_budget_gb

LEARN = ("auto", "always", "never")


class Progress:
    """One line per Levenberg-Marquardt iteration of a batched fit, and news, on stderr.

    ``progress(stage, iteration, cost)`` and ``progress.message(text)``; pass your own object
    with these two methods to :func:`diagnose` to route them elsewhere.
    """

    def __init__(self, stream=None):
        import sys
        import time

        self._clock = time.perf_counter
        self.stream, self.t0 = stream or sys.stderr, time.perf_counter()

    def __call__(self, stage, iteration, cost):
        c = np.asarray(cost)
        self.stream.write(f"[{self._clock() - self.t0:6.1f} s] {stage:12s} iteration {iteration:3d}  "
                          f"best cost {np.nanmin(c):.4g}  members {c.size}\n")
        self.stream.flush()

    def message(self, text):
        self.stream.write(text + "\n")
        self.stream.flush()


def _effects(effects: Union[str, Sequence[str]]) -> list[str]:
    """``"all"``, ``"a,b"`` or a list of catalogue names, validated by :func:`lsdjax.catalogue.parse_effects`."""
    return parse_effects(effects if isinstance(effects, str) else ",".join(effects))


def check_options(*, max_iterations, learn, learn_steps, cli: bool = False):
    """Validate :func:`diagnose`'s numeric and choice options before any work."""
    name = (lambda n: "--" + n.replace("_", "-")) if cli else (lambda n: n)
    for key, value in (("max_iterations", max_iterations), ("learn_steps", learn_steps)):
        if not isinstance(value, (int, np.integer)) or value < 1:
            raise LsdjaxError(f"{name(key)} {value!r}: must be an integer of at least 1")
    if learn not in LEARN:
        raise LsdjaxError(f"{name('learn')} {learn!r}: choose from {', '.join(LEARN)}")


def _as_baseline_set(baseline):
    """A baseline given as a ParameterSet, a params TOML or an Identification, as a ParameterSet (read once)."""
    if hasattr(baseline, "parameters") and isinstance(getattr(baseline, "parameters"), ParameterSet):
        return baseline.parameters  # an Identification
    if isinstance(baseline, ParameterSet):
        return baseline
    from ..params import load_parameter_set

    return load_parameter_set(Path(baseline))


def baseline_sets_of(baseline: Union[ParameterSet, str, os.PathLike, dict, None]) -> Optional[dict]:
    """damper -> identified parameters, from a ParameterSet, a params TOML (an earlier ``lsdjax.fit``),
    an :class:`lsdjax.fit.Identification` or such a dict; ``None`` stays ``None``."""
    if baseline is None or isinstance(baseline, dict):
        return baseline
    return {d: {k: float(getattr(p, k)) for k in IDENTIFIED} for d, p in _as_baseline_set(baseline).dampers.items()}


def baseline_errors_of(baseline) -> Optional[dict]:
    """damper -> {parameter: standard error} of a baseline given as a ParameterSet, a params TOML or an
    Identification (the file's ``[damper.N.std_error]`` tables, as ``lsdjax.fit`` writes them); ``None``
    for a dict of sets, ``None``, or a set without errors."""
    if baseline is None or isinstance(baseline, dict):
        return None
    errors = {d: {k: float(v) for k, v in e.items() if k in IDENTIFIED and np.isfinite(v)}
              for d, e in (_as_baseline_set(baseline).std_error or {}).items()}
    return {d: e for d, e in errors.items() if e} or None


def baseline_correlations_of(baseline) -> Optional[dict]:
    """damper -> ``{"names": [...], "matrix": [[...]]}``: the correlation of a baseline's parameters within
    each damper, from a params TOML, ParameterSet or Identification that carries them (``lsdjax.fit``'s
    ``[lsdjax.correlation.damper_N]``); ``None`` where it carries none.  A malformed table (not square,
    names it does not identify, entries outside [-1, 1]) is an error naming it."""
    if baseline is None or isinstance(baseline, dict):
        return None
    table = ((_as_baseline_set(baseline).extra or {}).get("lsdjax", {}) or {}).get("correlation")
    if not table:
        return None
    out = {}
    for key, c in table.items():
        where = f"--baseline [lsdjax.correlation.{key}]"
        try:
            d = int(str(key).removeprefix("damper_"))
            names = [str(n) for n in c["names"]]
            m = np.asarray(c["matrix"], dtype=np.float64)
        except (KeyError, TypeError, ValueError) as exc:
            raise LsdjaxError(f"{where}: needs 'names' and a numeric 'matrix' ({exc})") from None
        if m.shape != (len(names), len(names)) or not np.all(np.isfinite(m)) or np.any(np.abs(m) > 1.0 + 1e-9):
            raise LsdjaxError(f"{where}: the matrix must be {len(names)} x {len(names)}, finite, with entries in [-1, 1]")
        unknown = [n for n in names if n not in IDENTIFIED]
        if unknown:
            raise LsdjaxError(f"{where}: {unknown} are not identified damper parameters")
        out[d] = {"names": names, "matrix": m.tolist()}
    return out or None


def _checkpointing(ck: Path, resume: bool, message):
    """``(stage_cache, iterations)`` of :func:`._run.diagnose_loop` that save into (and, with ``resume``,
    load from) the folder ``ck``: each finished stage as ``name.pkl``, each batched fit's last
    iteration as ``name.iterations.pkl``, written whole (temporary file, then rename)."""

    def stage_cache(name, fn):
        path = ck / f"{name}.pkl"
        if resume and path.exists():
            message(f"{name}: loaded from checkpoint")
            return pickle.loads(path.read_bytes())
        message(f"{name}: running")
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

        state = pickle.loads(path.read_bytes()) if (resume and path.exists()) else None
        if state is not None and not (ck / f"{name.split('.')[0]}.pkl").exists():
            message(f"{name}: continuing from iteration {state['iteration']}")
        return save, state

    return stage_cache, iterations


def diagnose(dataset, *, effects: Union[str, Sequence[str]] = "all", baseline=None, config=None, progress=True,
             max_iterations: int = 10, learn: str = "auto", learn_steps: int = GN_ITERATIONS, polish: bool = True,
             checkpoint_dir=None, resume: bool = False, offsets: bool = True, gains: bool = True,
             noise_model: str = "free fall") -> Diagnosis:
    """Locate where the paper's model and the recordings disagree, name the missing effect, model it.

    ``dataset``: a :class:`lsdjax.data.Dataset` or its folder; ``truth.toml`` is never read.
    ``effects``: ``"all"``, catalogue names (a list or ``"a,b"``; ``lsdjax.catalogue.CATALOGUE``).
    ``baseline``: the damper sets to start from instead of identifying them again (a
    :class:`ParameterSet`, an :class:`lsdjax.fit.Identification`, a params TOML of ``lsdjax.fit``
    or a diagnosis's ``baseline_params.toml``).  ``config``: the fixed parameters (default
    configs/paper.toml).  ``max_iterations``: Levenberg-Marquardt iterations per batched fit.
    ``learn``: look beyond the catalogue (:mod:`lsdjax.diagnose._beyond`: where physics is missing, a
    few-term form with units and its reading, refitted with the physics and tested held-out) when the
    best model leaves structure (``"auto"``), ``"always"`` or ``"never"`` (at most ``learn_steps``
    Gauss-Newton iterations per place).  ``polish``:
    refit the winner with each damper's discharge coefficient free before naming its values.
    ``progress``: ``True`` (lines on stderr), ``False`` or an object like :class:`Progress`.
    ``checkpoint_dir``: a folder where each finished stage and the batched fits' iterations are
    saved; with ``resume=True`` they are loaded instead of rerun (the caller makes sure they
    belong to this run: ``python -m lsdjax.diagnose`` fingerprints its options).
    ``offsets``: profile a zero offset of every recorded drop series with the physics (and zero
    the drops from their free fall for the baseline identification); ``gains``: profile a gain of
    every force transducer (shared by the drops it recorded); both are reported with standard
    errors and never named as a finding (:mod:`lsdjax.nuisance`).  ``noise_model``: ``"free
    fall"`` models each transducer's noise (colour included) from the drops' free fall and whitens
    the residuals with it; ``"white"`` takes each record's white level (docs/noise.md).

    Returns a :class:`Diagnosis`: ``.finding`` (``"none"`` or the effect, ``"a+b"`` for a pair),
    ``.ranking``, ``.located``, ``.model`` (a ParameterSet of the improved model), ``.partial`` (the
    finding leaves chi2/N above 2), ``.tentative`` (a second effect found but not named: the pair
    still left chi2/N above 2) and ``.save(out_dir)``.  Every option is checked before any work.
    """
    check_options(max_iterations=max_iterations, learn=learn, learn_steps=learn_steps)
    memory_budget_gb()  # a malformed $LSDJAX_MEMORY_BUDGET_GB fails here, before any work
    limit_arenas()  # the C heap's arenas capped: stage after stage, each thread's own arena kept its high-water mark
    for key, value in (("offsets", offsets), ("gains", gains)):
        if not isinstance(value, bool):
            raise LsdjaxError(f"{key} {value!r}: expected True or False")
    if noise_model not in ("free fall", "white"):
        raise LsdjaxError(f"noise_model {noise_model!r}: expected 'free fall' or 'white'")
    from ..nuisance import Nuisances

    nuisances = Nuisances(offsets=offsets, gains=Nuisances().gains if gains else ())
    chosen = _effects(effects)
    from ..fit import as_dataset, as_parameter_set

    report = progress
    if progress is True:
        report = Progress()
    elif progress is False or progress is None:
        report = None
    elif not (callable(progress) and callable(getattr(progress, "message", None))):
        raise LsdjaxError("progress: expected True, False or an object with __call__(stage, iteration, cost) and message(text)")
    data = as_dataset(dataset)
    pset = as_parameter_set(config)
    baseline = baseline if baseline is None or isinstance(baseline, dict) else _as_baseline_set(baseline)  # read once
    given, given_errors = baseline_sets_of(baseline), baseline_errors_of(baseline)
    given_correlations = baseline_correlations_of(baseline)
    ck = check_folder(checkpoint_dir, "checkpoint_dir") if checkpoint_dir is not None else None
    message = report.message if report is not None else (lambda text: None)

    stage_cache, iterations = _checkpointing(ck, resume, message) if ck is not None else (None, None)
    diag = diagnose_loop(data, pset.parameters("mean"), chosen, progress=report, message=message, stage_cache=stage_cache,
                         max_iterations=max_iterations, given_sets=given, given_errors=given_errors,
                         given_correlations=given_correlations, learn=learn,
                         learn_steps=learn_steps,
                         iterations=iterations, polish=polish, nuisances=nuisances, noise_model=noise_model)
    import dataclasses

    return dataclasses.replace(diag, dataset=data, effects=chosen, parameter_set=pset)


__all__ = ["CATALOGUE", "Diagnosis", "Progress", "check_options", "diagnose"]
