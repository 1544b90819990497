"""The catalogue of candidate missing effects: the registry a diagnosis and synthetic campaigns draw from.

Each candidate is one physics module (``lsdjax.physics.<module>``) behind the shared
:class:`lsdjax.physics.Effect` interface (or, for sensors and initial conditions, a small
module of the same style), with a handful of parameters, their bounds and neutral values
(the value at which the candidate is exactly the paper's model), a documented signature (how
it shows in recordings), the range from which :mod:`lsdjax.synth` draws an amplitude when it
conceals the effect in a campaign, and what a diagnosis needs to know of it: the candidate it
extends, and a start hint (:meth:`Candidate.hint`) from what the diagnosis has located.

:func:`build_variant` names candidates and gets the :class:`lsdjax.simulation.ModelVariant`
(the paper's model plus those effects) that :mod:`lsdjax.simulation`'s drop path simulates.
Used by :mod:`lsdjax.synth` (to conceal effects), :mod:`lsdjax.diagnose` (to fit them) and
:mod:`lsdjax.sweep` (to sweep an improved model).

``python -m lsdjax.diagnose --list`` prints this catalogue.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable, Mapping, NamedTuple, Optional, Sequence

import numpy as np

from . import _x64  # noqa: F401
from .errors import ParameterError
from .physics.asymmetric_landing import AsymmetricLanding, tilt_from_touchdowns
from .physics.body_flexibility import BodyMode, SecondBodyMode, spectral_start_hz, uncoupled_frequency_hz
from .physics.ground_compliance import CompliantGround
from .physics.joint_freeplay import AuxJointFreeplay, MainJointFreeplay
from .physics.strut_compliance import StrutCompliance
from .physics.transducer import SensorChain, TransducerDynamics, TransducerResonance
from .simulation import ModelVariant, model_variant
from .systems import DamperModel


class Evidence:
    """What a diagnosis knows when it first fits a candidate, as plain data for :meth:`Candidate.hint`.

    ``drops``: the dataset's drop tests (objects with ``time_s``, ``drop_height_m`` and
    ``stroke_m``, leg -> array, as :class:`lsdjax.data.DropTest`); ``legs``: the damper numbers
    recorded; ``gravity_m_s2``; ``accel_peaks``: a function returning the spectral peaks (Hz) of
    the body acceleration's residuals that stand out above the noise (significant residual and
    spectral peak), in the located order, of the model the candidate is added to (the baseline
    when candidates are screened, the winner in the pair stage).  The peaks are computed on
    first use (:attr:`accel_peaks_hz`) and kept, since locating a model's residuals costs.
    """

    def __init__(self, drops: Sequence, legs: Sequence[int], gravity_m_s2: float, accel_peaks: Callable[[], Sequence[float]]):
        self.drops, self.legs, self.gravity_m_s2, self._accel_peaks = list(drops), list(legs), float(gravity_m_s2), accel_peaks

    @functools.cached_property
    def accel_peaks_hz(self) -> tuple[float, ...]:
        return tuple(float(f) for f in self._accel_peaks())


class Hint(NamedTuple):
    """A candidate's start values from :class:`Evidence` (``values``: parameter -> value) and the note
    a diagnosis reports for them."""

    values: dict
    note: str


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One catalogue entry.

    ``where``: ``"landing"`` (an effect of the 3-DOF system), ``"damper"`` (an effect of the
    damper, so also of the local and quasi-static models), ``"sensors"`` (observation model)
    or ``"initial"`` (initial conditions).  ``fit`` names the parameters a diagnosis fits
    (the others stay at their class defaults); ``log`` those fitted on a log scale;
    ``conceal`` the uniform range per parameter that :mod:`lsdjax.synth` draws from;
    ``start`` the fit's start values: close to neutral (a candidate starts as nearly the paper's
    model, so its fit can only improve on the baseline), off the bound where the bounded
    transform is flat.  ``quasi_static``: the quasi-static tests see the effect (the reduced
    quasi-static model carries it and it changes the recorded force), so a diagnosis refits the
    quasi-static parameters along its parameter (:mod:`lsdjax.diagnose._carry`) instead of
    taking the baseline's, which were identified without it.  ``extends``: the candidate this one
    refines (a second body mode extends the first): a diagnosis does not screen it alone, it
    tries it only together with that candidate, when that one wins and leaves more to explain
    (the pair stage of :func:`lsdjax.diagnose`).  ``start_hint(candidate, evidence) -> Hint | None``:
    start values from what the diagnosis has located (:meth:`hint`), called when the candidate is
    first fitted (screened, or an extension in the pair stage); ``None``: :attr:`start` only.
    ``start_points(candidate, evidence) -> [values, ...]``: extra starts a multi-parameter candidate's
    global stage evaluates besides its coarse design (:meth:`design`), from the candidate's physics
    and what is located (a body mode's own frequency from the coupled peak at several modal masses).
    ``negligible``: per fitted parameter, the distance from neutral below which the effect does not
    matter physically (its largest consequence in a landing stays at or below the noise of the
    channel it acts on; each value is justified in ``docs/diagnose.md``): a fit whose every
    parameter sits that close to neutral is not named (:meth:`is_negligible`).
    """

    name: str
    title: str
    module: Any
    where: str
    fit: tuple[str, ...]
    conceal: Mapping[str, tuple[float, float]]
    start: Mapping[str, float]
    log: tuple[str, ...] = ()
    quasi_static: bool = False
    extends: str = ""
    start_hint: Optional[Callable[["Candidate", Evidence], Optional[Hint]]] = None
    negligible: Mapping[str, float] = dataclasses.field(default_factory=dict)
    start_points: Optional[Callable[["Candidate", Evidence], list]] = None

    def is_negligible(self, values: Mapping[str, float]) -> bool:
        """Every fitted parameter within :attr:`negligible` of its neutral value (``values``: parameter ->
        value); False when the candidate states no size."""
        if not self.negligible:
            return False
        return all(abs(float(values[p]) - self.neutral(p)) < self.negligible[p] for p in self.fit if p in values)

    @property
    def signature(self) -> str:
        return self.module.signature

    def bounds(self, p: str) -> tuple[float, float]:
        lo, hi, _, _ = self.module.parameters[p]
        return float(lo), float(hi)

    def neutral(self, p: str) -> float:
        return float(self.module.parameters[p][2])

    def scan_range(self, p: str) -> tuple[float, float]:
        """The range a diagnosis scans for ``p``'s start: from the fit's start 80 % of the way to
        the bound farther from neutral (in log when that bound is below a positive start, as the
        ground's stiffness factor, else linearly), so the scan never sits on the bound, where the
        bounded transform is flat."""
        lo, hi = self.bounds(p)
        s0 = float(self.start.get(p, self.neutral(p)))
        far = lo if abs(self.neutral(p) - hi) < abs(self.neutral(p) - lo) else hi
        return s0, (s0 * (far / s0) ** 0.8 if 0 < far < s0 else s0 + 0.8 * (far - s0))

    def design_range(self, p: str) -> tuple[float, float]:
        """The range a multi-parameter candidate's coarse design covers for ``p``: :meth:`scan_range` when the
        neutral value sits on a bound (a size that grows from zero), else the bounds inset by a tenth of
        the range in the parameter's own scale (log for :attr:`log` parameters)."""
        lo, hi = self.bounds(p)
        n = self.neutral(p)
        if min(abs(n - lo), abs(n - hi)) <= 1e-12 * max(abs(lo), abs(hi), 1.0):
            return self.scan_range(p)
        if p in self.log and lo > 0:
            a, b = np.log(lo), np.log(hi)
            return float(np.exp(a + 0.1 * (b - a))), float(np.exp(b - 0.1 * (b - a)))
        return lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo)

    def design(self, points: int = 12, evidence: Optional[Evidence] = None) -> list[dict]:
        """Starts of this candidate's global stage: ``points`` values of its fitted parameters from a Halton
        sequence over :meth:`design_range` (geometric for positive ranges of :attr:`log` parameters and
        for ranges that grow from near zero, else linear), then its own :attr:`start_points` from
        ``evidence``.  Deterministic, so two runs evaluate the same starts."""
        u = halton(points, len(self.fit))
        out = []
        for row in u:
            vals = {}
            for j, p in enumerate(self.fit):
                a, b = self.design_range(p)
                geometric = a > 0 and b > 0 and (p in self.log or max(a, b) / min(a, b) > 20)
                vals[p] = float(a * (b / a) ** row[j]) if geometric else float(a + (b - a) * row[j])
            out.append(vals)
        if self.start_points is not None and evidence is not None:
            out += [dict(v) for v in self.start_points(self, evidence)]
        return out

    def unit(self, p: str) -> str:
        return self.module.parameters[p][3]

    def make(self, values: Optional[Mapping[str, Any]] = None):
        """The effect module with ``values`` (others at their defaults)."""
        values = dict(values or {})
        unknown = set(values) - set(self.module.parameters)
        if unknown:
            raise ParameterError(f"candidate {self.name}: unknown parameter(s) {sorted(unknown)}; it has {sorted(self.module.parameters)}")
        return self.module(**values)

    def hint(self, evidence: Evidence) -> Optional[Hint]:
        """Start values for this candidate's fit from ``evidence`` (its own :attr:`start_hint`), or ``None``
        when it has no hint or the evidence gives none (the fit then starts from :attr:`start`)."""
        return self.start_hint(self, evidence) if self.start_hint is not None else None

    def draw(self, rng: np.random.Generator) -> dict[str, float]:
        """Random concealed amplitude: each parameter uniform in its ``conceal`` range."""
        return {p: float(rng.uniform(lo, hi)) for p, (lo, hi) in self.conceal.items()}

    def describe(self) -> str:
        lines = [f"{self.name}: {self.title} [{self.where}; module lsdjax.physics.{self.module.__module__.rsplit('.', 1)[-1]}]"]
        for p in self.fit:
            lo, hi = self.bounds(p)
            lines.append(f"    {p} in [{lo:g}, {hi:g}] {self.unit(p)}, neutral {self.neutral(p):g}")
        if self.quasi_static:
            lines.append("    quasi-static tests: carried along (a diagnosis refits their parameters along this one's)")
        if self.extends:
            lines.append(f"    extends {self.extends}: tried only together with it (not screened alone)")
        lines.append(f"    signature: {self.signature}")
        return "\n".join(lines)


def _damper_candidates() -> list[Candidate]:
    """The damper-side candidates (separate modules; imported here so a missing one fails loudly)."""
    from .physics.air_release import AirRelease
    from .physics.oil_heating import OilHeating
    from .physics.reynolds_discharge import ReynoldsDischarge
    from .physics.viscous_seal_friction import ViscousSealFriction
    from .physics.wall_compliance import WallCompliance

    return [
        Candidate("reynolds_discharge", "Reynolds-dependent discharge coefficient (laminar-turbulent transition)",
                  ReynoldsDischarge, "damper", ("transition_reynolds",), {"transition_reynolds": (800.0, 3000.0)},
                  {"transition_reynolds": 20.0}, negligible={"transition_reynolds": 200.0}),
        Candidate("air_release", "entrained-air dissolution and release", AirRelease, "damper", ("rate_per_s",),
                  {"rate_per_s": (30.0, 150.0)}, {"rate_per_s": 0.5}, negligible={"rate_per_s": 1.0}),
        Candidate("wall_compliance", "cylinder wall compliance", WallCompliance, "damper", ("wall_compliance_per_Pa",),
                  {"wall_compliance_per_Pa": (4.0e-10, 1.2e-9)}, {"wall_compliance_per_Pa": 1.0e-11}, quasi_static=True,
                  negligible={"wall_compliance_per_Pa": 3.0e-11}),
        Candidate("oil_heating", "oil heating and viscosity change", OilHeating, "damper",
                  ("viscosity_temperature_coefficient_per_K",), {"viscosity_temperature_coefficient_per_K": (0.03, 0.08)},
                  {"viscosity_temperature_coefficient_per_K": 1.0e-3},
                  negligible={"viscosity_temperature_coefficient_per_K": 2.0e-3}),
        Candidate("viscous_seal_friction", "viscous seal friction (another seal-friction law)", ViscousSealFriction, "damper",
                  ("viscous_coefficient_N_s_m",), {"viscous_coefficient_N_s_m": (300.0, 1000.0)},
                  {"viscous_coefficient_N_s_m": 5.0}, negligible={"viscous_coefficient_N_s_m": 20.0}),
    ]


def halton(n: int, dims: int) -> np.ndarray:
    """The first ``n`` points (after the origin) of the Halton sequence in ``[0, 1)^dims`` (bases 2, 3, 5, ...)."""
    primes = [2, 3, 5, 7, 11, 13, 17, 19][:dims]
    out = np.zeros((n, dims))
    for j, base in enumerate(primes):
        for i in range(n):
            k, f, x = i + 1, 1.0, 0.0
            while k > 0:
                f /= base
                x += f * (k % base)
                k //= base
            out[i, j] = x
    return out


def _body_mode_points(cand: Candidate, ev: Evidence) -> list:
    """body_flexibility's physical starts: the mode's own frequency from the acceleration residual's
    spectral peak at modal mass fractions 0.1-0.4 and damping ratios 0.02 and 0.06
    (:func:`lsdjax.physics.body_flexibility.uncoupled_frequency_hz`: a mode of modal mass
    ``phi m_u`` on stiff legs rings above its own frequency)."""
    lo, hi = cand.bounds("frequency_hz")
    f = spectral_start_hz(ev.accel_peaks_hz, 2 * lo, hi)
    if f is None:
        return []
    return [{"mass_fraction": phi, "frequency_hz": float(np.clip(uncoupled_frequency_hz(f, phi), lo, hi)), "damping_ratio": z}
            for phi in (0.1, 0.2, 0.3, 0.4) for z in (0.02, 0.06)]


def _body_mode_hint(cand: Candidate, ev: Evidence) -> Optional[Hint]:
    """body_flexibility's start: the acceleration residual's spectral peak, when the residual stands out
    above the noise and the peak lies in the band a body mode can take (twice the frequency's lower
    bound up to its upper bound)."""
    lo, hi = cand.bounds("frequency_hz")
    f = spectral_start_hz(ev.accel_peaks_hz, 2 * lo, hi)
    if f is None:
        return None
    return Hint({"frequency_hz": f}, f"{cand.name} fitted from the acceleration residual's spectral peak, {f:.1f} Hz.")


def _second_mode_hint(cand: Candidate, ev: Evidence) -> Optional[Hint]:
    """second_body_mode's start (the pair stage, beside the winning first mode): the spectral peak of the
    winner's acceleration residual, when it stands out above the noise inside the mode's frequency range."""
    lo, hi = cand.bounds("frequency_hz")
    f = spectral_start_hz(ev.accel_peaks_hz, lo, hi)
    if f is None:
        return None
    return Hint({"frequency_hz": f}, f"{cand.name} fitted from the spectral peak of the winner's acceleration residual, {f:.1f} Hz.")


def _tilt_hint(cand: Candidate, ev: Evidence) -> Optional[Hint]:
    """asymmetric_landing's start: the tilt the legs' touchdown times imply (:func:`tilt_from_touchdowns`),
    inside 95 % of the bounds; a large tilt is far from the catalogue's near-level start (measured:
    10 iterations from there reached 1.3 of 10.3 mm)."""
    tilt = tilt_from_touchdowns(ev.drops, ev.legs, ev.gravity_m_s2)
    if tilt is None:
        return None
    lo, hi = cand.bounds("tilt_x_m")
    values = {p: float(np.clip(v, 0.95 * lo, 0.95 * hi)) for p, v in zip(("tilt_x_m", "tilt_y_m"), tilt)}
    return Hint(values, f"{cand.name} fitted from the tilt the legs' touchdown times imply: "
                + ", ".join(f"{p} {1e3 * v:.2f} mm" for p, v in values.items()) + ".")


def _build_catalogue() -> dict[str, Candidate]:
    cands = [
        Candidate("body_flexibility", "main-body flexibility (one structural mode, its shape at the accelerometer)", BodyMode,
                  "landing", ("mass_fraction", "frequency_hz", "damping_ratio", "accel_participation"),
                  {"mass_fraction": (0.15, 0.35), "frequency_hz": (18.0, 40.0), "damping_ratio": (0.02, 0.08)},
                  {"mass_fraction": 0.02, "frequency_hz": 30.0, "damping_ratio": 0.05, "accel_participation": 0.01},
                  log=("frequency_hz", "damping_ratio"), start_hint=_body_mode_hint, start_points=_body_mode_points,
                  negligible={"mass_fraction": 0.01, "frequency_hz": float("inf"), "damping_ratio": float("inf"),
                              "accel_participation": 0.02}),
        Candidate("second_body_mode", "main-body flexibility: a second structural mode", SecondBodyMode, "landing",
                  ("mass_fraction", "frequency_hz", "damping_ratio"),
                  {"mass_fraction": (0.08, 0.15), "frequency_hz": (45.0, 75.0), "damping_ratio": (0.02, 0.05)},
                  {"mass_fraction": 0.02, "frequency_hz": 60.0, "damping_ratio": 0.05}, log=("frequency_hz", "damping_ratio"),
                  extends="body_flexibility", start_hint=_second_mode_hint,
                  negligible={"mass_fraction": 0.01, "frequency_hz": float("inf"), "damping_ratio": float("inf")}),
        Candidate("strut_compliance", "leg/strut bending compliance in series with the damper", StrutCompliance, "landing",
                  ("compliance_m_N",), {"compliance_m_N": (3.0e-7, 1.0e-6)}, {"compliance_m_N": 5.0e-9},
                  negligible={"compliance_m_N": 1.0e-9}),
        Candidate("main_joint_freeplay", "freeplay in the main strut joints", MainJointFreeplay, "landing", ("gap_m",),
                  {"gap_m": (0.7e-3, 2.0e-3)}, {"gap_m": 2.0e-5}, negligible={"gap_m": 5.0e-5}),
        Candidate("aux_joint_freeplay", "freeplay in the aux strut joints", AuxJointFreeplay, "landing", ("gap_m",),
                  {"gap_m": (1.0e-3, 3.0e-3)}, {"gap_m": 2.0e-5}, negligible={"gap_m": 5.0e-5}),
        Candidate("compliant_ground", "compliant ground (its own stiffness, damping and exponent)", CompliantGround, "landing",
                  ("stiffness_factor", "damping_factor", "exponent_ratio"),
                  {"stiffness_factor": (0.01, 0.1)}, {"stiffness_factor": 0.9, "damping_factor": 1.0, "exponent_ratio": 1.0},
                  log=("stiffness_factor", "damping_factor"),
                  negligible={"stiffness_factor": 0.1, "damping_factor": 0.1, "exponent_ratio": 0.02}),
        *_damper_candidates(),
        Candidate("transducer_dynamics", "transducer dynamics (low-pass and delay per sensor)", TransducerDynamics, "sensors",
                  ("stroke_lag_s", "force_lag_s", "accel_lag_s", "delay_s"),
                  {"force_lag_s": (0.7e-3, 2.0e-3), "accel_lag_s": (0.7e-3, 2.0e-3), "delay_s": (0.2e-3, 0.8e-3)},
                  {"stroke_lag_s": 1.0e-5, "force_lag_s": 1.0e-5, "accel_lag_s": 1.0e-5, "delay_s": 1.0e-5},
                  negligible={"stroke_lag_s": 2.0e-5, "force_lag_s": 2.0e-5, "accel_lag_s": 2.0e-5, "delay_s": 2.0e-5}),
        Candidate("transducer_resonance", "second-order transducers (natural period and damping per sensor kind)",
                  TransducerResonance, "sensors", ("force_period_s", "force_damping_ratio", "accel_period_s", "accel_damping_ratio"),
                  {"force_period_s": (1.6e-4, 8.0e-4), "force_damping_ratio": (0.1, 0.5)},
                  {"force_period_s": 1.0e-5, "force_damping_ratio": 0.7, "accel_period_s": 1.0e-5, "accel_damping_ratio": 0.7},
                  log=("force_damping_ratio", "accel_damping_ratio"),
                  negligible={"force_period_s": 2.0e-5, "force_damping_ratio": float("inf"), "accel_period_s": 2.0e-5,
                              "accel_damping_ratio": float("inf")}),
        Candidate("asymmetric_landing", "asymmetric landing (tilted vehicle)", AsymmetricLanding, "initial",
                  ("tilt_x_m", "tilt_y_m"), {"tilt_x_m": (-0.012, 0.012), "tilt_y_m": (-0.012, 0.012)},
                  {"tilt_x_m": 1.0e-4, "tilt_y_m": -1.0e-4}, start_hint=_tilt_hint,
                  negligible={"tilt_x_m": 1.0e-4, "tilt_y_m": 1.0e-4}),
    ]
    out = {c.name: c for c in cands}
    for c in cands:
        if c.extends and c.extends not in out:
            raise ParameterError(f"catalogue: {c.name} extends {c.extends!r}, which the catalogue does not have")
    return out


CATALOGUE: dict[str, Candidate] = _build_catalogue()


def get(name: str) -> Candidate:
    if name not in CATALOGUE:
        raise ParameterError(f"unknown candidate effect {name!r}; the catalogue has: {', '.join(CATALOGUE)}")
    return CATALOGUE[name]


def check_values(values: Mapping[str, Mapping[str, Any]], where: str) -> dict[str, dict[str, float]]:
    """Catalogue effects and parameter values ``{name: {parameter: value}}``, checked: known
    names and parameters, finite numbers inside the catalogue's bounds.  ``where`` names the
    source in the error (a file and table, an option)."""
    out = {}
    for name, vals in values.items():
        if name not in CATALOGUE:
            raise ParameterError(f"{where}: unknown candidate effect {name!r}; the catalogue has: {', '.join(CATALOGUE)}")
        cand = CATALOGUE[name]
        if not isinstance(vals, Mapping):
            raise ParameterError(f"{where}.{name}: expected a table of parameter values, got {vals!r}")
        out[name] = {}
        for k, v in vals.items():
            if k not in cand.module.parameters:
                raise ParameterError(f"{where}.{name}: unknown parameter {k!r}; {name} has {sorted(cand.module.parameters)}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ParameterError(f"{where}.{name}.{k} = {v!r}: expected a finite number")
            lo, hi = cand.bounds(k)
            if not lo <= float(v) <= hi:
                raise ParameterError(f"{where}.{name}.{k} = {v:g} {cand.unit(k)}: outside the catalogue's range [{lo:g}, {hi:g}]")
            out[name][k] = float(v)
    return out


def effects_of(pset) -> dict[str, dict[str, float]]:
    """The catalogue effects a parameter file carries, ``{name: {parameter: value}}`` (checked).

    They live in the file's ``[lsdjax.effects.NAME]`` tables (a table of lsdjax's own, which
    the lsd-params/1 contract lets a file carry): ``lsdjax.diagnose`` writes the effect it
    found there, with its fitted values, in the improved model's ``params.toml``, and
    ``lsdjax.simulate`` simulates it.  Empty for a file without them (the paper's model).
    """
    table = pset.extra.get("lsdjax", {}).get("effects", {})
    where = f"{pset.source or 'parameter set'} [lsdjax.effects]"
    if not isinstance(table, Mapping):
        raise ParameterError(f"{where}: expected tables [lsdjax.effects.NAME], got {table!r}")
    return check_values(table, where)


def parse_effects(text: str) -> list[str]:
    """``all`` or comma-separated catalogue names, validated; errors name ``--effects``.

    A name not in the catalogue raises :class:`ParameterError` with the nearest catalogue
    name (``--effects 'body_flex': unknown effect 'body_flex' (did you mean
    body_flexibility?)``); so does an extension named without the effect it extends.
    """
    import difflib

    if text.strip() == "all":
        return list(CATALOGUE)
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise ParameterError(f"--effects {text!r}: expected 'all' or catalogue names (python -m lsdjax.diagnose --list)")
    for n in names:
        if n not in CATALOGUE:
            close = difflib.get_close_matches(n, list(CATALOGUE), n=1, cutoff=0.6)
            hint = f"did you mean {close[0]}?" if close else "python -m lsdjax.diagnose --list shows the catalogue"
            raise ParameterError(f"--effects {text!r}: unknown effect {n!r} ({hint})")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ParameterError(f"--effects {text!r}: {', '.join(dup)} named twice")
    for n in names:
        base = get(n).extends
        if base and base not in names:
            raise ParameterError(f"--effects {text!r}: {n} extends {base} and is tried only together with it; name {base} too")
    return names


def build_variant(values: Mapping[str, Mapping[str, Any]], base_damper: DamperModel = DamperModel(),
                  base_landing_effects: Optional[Sequence] = None, discovered: Sequence = ()) -> ModelVariant:
    """The :class:`lsdjax.simulation.ModelVariant` with each named candidate at the given parameter values.

    ``values``: ``{name: {parameter: value}}``; each candidate's effect goes where its entry says
    (:attr:`Candidate.where`: the damper's or the landing's effects after the base ones, the sensor
    model, the initial tilt), assembled by :func:`lsdjax.simulation.model_variant`.  Values may be
    tracers (the variant is built inside jit/vmap when a diagnosis fits it).  ``discovered``:
    :mod:`lsdjax.physics.discovered_term` effects found beyond the catalogue, each placed at its
    place (:func:`place_discovered`).
    """
    slots = {"damper": [], "landing": [], "sensors": [], "initial": []}
    for name, vals in values.items():
        cand = get(name)
        slots[cand.where].append(cand.make(vals))
    if discovered:
        base_damper, base_landing_effects, sensor_terms = place_discovered(discovered, base_damper, base_landing_effects)
        slots["sensors"] += sensor_terms
    sens = slots["sensors"]
    sensors = None if not sens else sens[0] if len(sens) == 1 else SensorChain(tuple(sens))
    return model_variant(slots["damper"], slots["landing"], sensors=sensors,
                         asymmetry=(slots["initial"] or [None])[-1], base_damper=base_damper,
                         base_landing_effects=base_landing_effects)


def place_discovered(discovered: Sequence, base_damper: DamperModel = DamperModel(), base_landing_effects: Optional[Sequence] = None):
    """Put discovered terms (:mod:`lsdjax.physics.discovered_term`) where they act: the damper's places after the
    damper's own effects; the ground contact's right after :class:`~lsdjax.physics.GroundContact` (so the
    ground's friction reads the changed normal force); the body's after the landing's effects; the
    transducers' as sensor models.  Returns ``(damper, landing effects, sensor models)``."""
    from .physics.discovered_term import PLACES
    from .systems import Landing

    landing = list(Landing().effects if base_landing_effects is None else base_landing_effects)
    damper_terms, sensors = [], []
    for term in discovered:
        where = PLACES[term.place].where
        if where == "damper":
            damper_terms.append(term)
        elif where == "sensors":
            sensors.append(term)
        elif term.place == "ground_contact":
            at = next((i + 1 for i, e in enumerate(landing) if e.name == "ground_contact"), len(landing))
            landing.insert(at, term)
        else:
            landing.append(term)
    damper = DamperModel(cavitation=base_damper.cavitation, effects=tuple(base_damper.effects) + tuple(damper_terms))
    return damper, tuple(landing), sensors


def discovered_of(pset) -> list:
    """The discovered terms a parameter file carries (its ``[lsdjax.discovered.PLACE]`` tables, ``terms`` and
    ``coefficients``, as ``lsdjax.diagnose`` writes an improved model found beyond the catalogue), checked:
    known places and terms, one finite coefficient per term.  Empty for a file without them."""
    from .physics.discovered_term import PLACES, discovered_effect

    table = pset.extra.get("lsdjax", {}).get("discovered", {})
    where = f"{pset.source or 'parameter set'} [lsdjax.discovered]"
    if not isinstance(table, Mapping):
        raise ParameterError(f"{where}: expected tables [lsdjax.discovered.PLACE], got {table!r}")
    out = []
    for place, entry in table.items():
        if place not in PLACES:
            raise ParameterError(f"{where}: unknown place {place!r}; the places are {', '.join(PLACES)}")
        if not isinstance(entry, Mapping) or set(entry) - {"terms", "coefficients", "units", "reading"} \
                or "terms" not in entry or "coefficients" not in entry:
            raise ParameterError(f"{where}.{place}: expected terms = [...] and coefficients = [...] (and optionally units, reading)")
        terms, coefs = list(entry["terms"]), list(entry["coefficients"])
        known = [t.name for t in PLACES[place].terms]
        bad = [t for t in terms if t not in known]
        if bad:
            raise ParameterError(f"{where}.{place}: unknown term(s) {bad}; {place} has {known}")
        if len(terms) != len(coefs) or not terms:
            raise ParameterError(f"{where}.{place}: {len(terms)} term(s) but {len(coefs)} coefficient(s)")
        if any(isinstance(c, bool) or not isinstance(c, (int, float)) or not np.isfinite(c) for c in coefs):
            raise ParameterError(f"{where}.{place}.coefficients = {coefs!r}: expected finite numbers")
        out.append(discovered_effect(place, terms, [float(c) for c in coefs]))
    return out
