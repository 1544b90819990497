"""Synthetic test campaigns: simulate every test of a campaign, add sensor errors, write it.

``python -m lsdjax.synth --out DIR [--config ...] [--noise ...] [--seed N]`` writes, in the
exchange format of ``shared/DATA_FORMAT.md``:

* the quasi-static test of each damper (the last of two 0 -> 38 mm -> 0 cycles at
  0.2 mm/s, 30 Hz), with that damper's parameters;
* drops from 0.04 m (condition 1) and 0.10 m (condition 2), 0-0.5 s at 5 kHz, all four
  legs, each leg with its own damper's parameters (the symmetric 3-DOF model run once per
  leg; the body acceleration is the mean of the four quarter-vehicle models);
* white Gaussian sensor noise (defaults: stroke 0.05 mm, forces 10 N, acceleration
  0.5 m/s^2, quasi-static force 5 N, all rms), seeded;
* ``truth.toml``: every parameter, effect, noise level and the seed that made it.

The manifest says ``synthetic = true`` and the description starts with "SYNTHETIC".
The same seed and inputs give the same bytes.

Concealed effects: ``--conceal NAME[,NAME...]`` adds effects of the candidate catalogue
(:mod:`lsdjax.catalogue`; ``python -m lsdjax.diagnose --list``) to the simulated physics,
each with an amplitude drawn at random (seeded, from the documented range of each of its
parameters) unless given as ``NAME:param=value;param=value``.  :func:`simulate_campaign` also
takes any extra :class:`lsdjax.physics.Effect` for the damper and the landing.  Everything
concealed is recorded in ``truth.toml`` (``[[effects]]`` with parameters) and nowhere else:
the manifest says only that the campaign may carry concealed effects.

Sensor errors beyond white noise (all off by default; :class:`SensorErrors`, docs/synth.md).
Each recorded sample is ``gain * true + offset + drift + hum + pink + white noise``.
Channel keys: ``stroke_m``, ``main_force_N``, ``aux_force_N`` (``force_N`` means both),
``accel_m_s2`` of the drops; ``qs_force_N`` (and, for offsets only, ``qs_stroke_m``) of the
quasi-static tests.  Later items of one option override earlier ones.

* ``--drift KEY=RMS@TAU_S,...``: AR(1) drift of the given rms (channel units) and correlation
  time (s), ``x[n] = phi x[n-1] + rms sqrt(1 - phi^2) e[n]``, ``phi = exp(-dt / TAU_S)``,
  stationary from the first sample; e.g. ``stroke_m=2e-5@0.2,force_N=5@0.1``.
* ``--hum F:KEY=AMP,...[:harmonics=R2,R3,...]``: mains hum ``AMP sum_j R_j sin(2 pi j F t +
  phase_j)`` (``R_1 = 1``; ``AMP`` the fundamental's peak amplitude; phases uniform, drawn per
  test, channel, leg and harmonic); e.g. ``50:force_N=8,accel_m_s2=0.3:harmonics=0.3,0.1``.
  Hum reaches the quasi-static force only when ``qs_force_N`` is named: it is then sampled
  at 30 Hz as it is, so 50 Hz appears at 10 Hz and 60 Hz at 0 Hz (a constant), aliased.
* ``--pink KEY=RMS,...``: 1/f noise, white Gaussian noise shaped by ``1/sqrt(f)`` in the
  Fourier domain (mean removed), scaled to exactly ``RMS`` over each record.
* ``--offsets SPEC`` (zero offsets, channel units) and ``--gains SPEC`` (gain factors of
  ``main_force_N``, ``aux_force_N``, ``qs_force_N``): ``random`` draws every channel and leg
  with the default rms (:data:`DEFAULT_OFFSET_RMS`, :data:`DEFAULT_GAIN_RMS`);
  ``random:KEY=RMS,...`` with other rms; ``random-per-test`` / ``random-same`` say whether
  each test gets its own draw (a rig re-zeroes between tests; the default of ``random`` for
  offsets) or all tests share one per channel and leg (the default for gains, a
  calibration); ``KEY=VALUE,...`` gives fixed values for every test, ``KEY_k`` for leg
  (damper) ``k`` only, e.g. ``--offsets stroke_m=1e-4,main_force_N_2=-30`` or
  ``--gains force_N=1.01,qs_force_N_3=0.995``.  A drawn gain is ``1 + rms z``.
* ``--model-form smoothing=F,rtol=R,atol=A``: the truth is simulated with every smoothing
  width (the ``*_width_*`` fields of :class:`lsdjax.params.Smoothing`) times ``F`` and/or the
  drops' solver at ``rtol``/``atol``, so the campaign's model differs from the one that
  fits it (the quasi-static test keeps its own fixed solver).

``none`` (or an empty string) turns an option off.  Everything drawn and applied (every
offset and gain per test, column and leg, hum phases, drift and pink parameters, the model
form) is written to ``truth.toml`` (``[sensors]``, ``[model_form]``), and the manifest's
description says in words which of these the campaign carries.  A stroke pushed below the
format's -1 mm limit (or a force beyond 1 MN) is refused (:class:`LsdjaxError`), never
clipped.  Each kind of error draws from its own PCG64 stream (``[seed, kind, channel,
leg(, test)]``), so the white noise, and a campaign made without these options, are byte
for byte what they were.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
import zlib
from pathlib import Path
from types import MappingProxyType
from typing import ClassVar, Mapping, Optional, Sequence

import numpy as np

from . import __version__
from .errors import LsdjaxError
from .params import ParameterSet, default_config_path, load_parameter_set, parameter_set_to_toml
from .physics import Effect

CONDITIONS = {1: 0.04, 2: 0.10}
DEFAULT_NOISE = {"stroke_m": 5.0e-5, "force_N": 10.0, "accel_m_s2": 0.5, "qs_force_N": 5.0}


def _check_seed(seed, flag: str = "seed") -> int:
    """``seed`` as an int >= 0 (what numpy's PCG64 takes), else :class:`LsdjaxError` naming ``flag``."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise LsdjaxError(f"{flag} {seed!r}: expected an integer >= 0")
    return int(seed)


def parse_noise(text: str) -> dict[str, float]:
    """``default``, ``none``, or ``key=value`` pairs (keys of :data:`DEFAULT_NOISE`), comma separated."""
    if text in ("", "default"):
        return dict(DEFAULT_NOISE)
    if text == "none":
        return {k: 0.0 for k in DEFAULT_NOISE}
    out = dict(DEFAULT_NOISE)
    for item in text.split(","):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in DEFAULT_NOISE:
            raise LsdjaxError(f"--noise {text!r}: expected default, none or key=value with keys {sorted(DEFAULT_NOISE)}")
        try:
            v = float(value)
        except ValueError:
            raise LsdjaxError(f"--noise {text!r}: {key} = {value!r} is not a number") from None
        if not (np.isfinite(v) and v >= 0):
            raise LsdjaxError(f"--noise {text!r}: {key} must be a finite rms >= 0")
        out[key] = v
    return out


def _effect_record(effect) -> dict:
    """Name, equations and scalar parameters of an effect, for truth.toml."""
    if isinstance(effect, tuple):  # (catalogue name, values) of a concealed candidate
        from .catalogue import get

        name, values = effect
        cand = get(name)
        return {"name": name, "equations": cand.module.equations, "catalogue": True, "parameters": dict(values)}
    params = {}
    for f in dataclasses.fields(effect):
        v = getattr(effect, f.name)
        if isinstance(v, (int, float)) or (hasattr(v, "shape") and np.ndim(v) == 0):
            params[f.name] = float(v)
    return {"name": effect.name, "equations": effect.equations, "parameters": params}


def parse_conceal(text: str, seed: int) -> dict[str, dict[str, float]]:
    """``NAME[:p=v;p=v][,NAME...]`` -> catalogue name -> parameter values (missing ones drawn, seeded)."""
    from .catalogue import get

    out = {}
    rng = np.random.Generator(np.random.PCG64([int(seed), 7]))  # a stream apart from the noise's
    for item in [t.strip() for t in text.split(",") if t.strip()]:
        name, _, rest = item.partition(":")
        try:
            cand = get(name.strip())
        except LsdjaxError as err:
            raise LsdjaxError(f"--conceal {item!r}: {err}") from None
        vals = cand.draw(rng)
        for kv in [x for x in rest.split(";") if x.strip()]:
            k, sep, v = kv.partition("=")
            k = k.strip()
            if not sep or k not in cand.module.parameters:
                raise LsdjaxError(f"--conceal {item!r}: expected param=value with params {sorted(cand.module.parameters)}")
            try:
                vals[k] = float(v)
            except ValueError:
                raise LsdjaxError(f"--conceal {item!r}: {k} = {v!r} is not a number") from None
            lo, hi = cand.bounds(k)
            if not lo <= vals[k] <= hi:
                raise LsdjaxError(f"--conceal {item!r}: {k} = {vals[k]:g} outside the catalogue's range [{lo:g}, {hi:g}]")
        out[cand.name] = vals
    return out


def _compose(base: Sequence[Effect], added: Sequence[Effect]) -> tuple:
    """``base`` with each effect of ``added`` that shares a base effect's name in that one's place (so the
    effects after it see its forces), then the rest of ``added`` in order."""
    added = tuple(added)
    names = [e.name for e in added]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise LsdjaxError(f"simulate_campaign: effects named twice: {', '.join(dup)}")
    swap = {e.name: e for e in added}
    base_names = {e.name for e in base}
    return tuple(swap.get(e.name, e) for e in base) + tuple(e for e in added if e.name not in base_names)


def simulate_campaign(pset: ParameterSet, legs: Sequence, *, conditions: Sequence[int] = (1, 2), quasi_static: bool = True,
                      damper_effects: Sequence[Effect] = (), landing_effects: Sequence[Effect] = (),
                      conceal: Optional[dict] = None, solver=None, discovered: Sequence = ()):
    """Noise-free records of a campaign.

    ``legs`` lists, per leg, the damper table to use (``"mean"`` or a number); leg ``k``
    is recorded as damper ``k`` (1-based) when ``legs == ["mean"]*4``, else as the damper
    number itself. ``solver``: the drops' :class:`lsdjax.solver.SolverConfig` (``None``: the
    explicit reference, rtol 1e-6; :meth:`ModelForm.solver` for a model-form perturbation).
    ``damper_effects`` and ``landing_effects`` are added after the paper's; one named like one of
    the paper's effects (``ground_contact``, ``seal_friction``, ...) replaces it where it stands,
    so the effects after it (the ground friction after the ground contact) see what it computes.
    ``discovered``: terms found beyond the catalogue (:func:`lsdjax.catalogue.discovered_of`), each at its place.
    Returns ``(tests, raw)`` where ``raw`` maps test id to the full simulator outputs of the
    first leg (for plots and headline numbers).
    """
    import jax.numpy as jnp

    from .data import DropTest, QuasiStaticTest
    from .simulation import Simulation
    from .solver import SolverConfig
    from .systems import DamperModel, Landing

    from .catalogue import build_variant

    variant = build_variant(conceal or {}, base_damper=DamperModel(effects=_compose(DamperModel().effects, damper_effects)),
                            base_landing_effects=_compose(Landing().effects, landing_effects), discovered=discovered)
    damper, landing = variant.landing.damper, variant.landing
    numbers = list(range(1, len(legs) + 1)) if all(l == "mean" for l in legs) else [int(l) for l in legs]
    # the campaign's truth is integrated with the explicit reference solver (rtol 1e-6), whatever
    # solver a fit of it uses, so a fit never mistakes its own integration error for data
    solver = SolverConfig() if solver is None else solver
    sims = {n: Simulation(pset.parameters(which), damper=damper, landing=landing, solver=solver, name=f"damper {which}")
            for n, which in zip(numbers, legs)}
    offsets = ({n: float(variant.asymmetry.height_offsets_m(n)) for n in numbers} if variant.asymmetry is not None
               else {n: 0.0 for n in numbers})

    def observed(run):
        if variant.sensors is None:
            return run
        seen = variant.sensors.observe(jnp.asarray(run["time_s"]), {k: jnp.asarray(v) for k, v in run.items()})
        return {k: np.asarray(v) for k, v in seen.items()}

    tests, raw = [], {}
    for cond in conditions:
        h = CONDITIONS[cond]
        runs = {n: observed(sims[n].drop(h + offsets[n])) for n in numbers}
        first = runs[numbers[0]]
        tid = f"drop-c{cond}"
        raw[tid] = first
        tests.append(DropTest.new(
            tid, cond, h, first["time_s"], {n: r["stroke_m"] for n, r in runs.items()}, sample_rate_hz=5000.0,
            main_force_N={n: r["main_force_N"] for n, r in runs.items()},
            aux_force_N={n: r["aux_force_N"] for n, r in runs.items()},
            accel_m_s2=np.mean([r["accel_m_s2"] for r in runs.values()], axis=0),
            file=f"drop_c{cond}.csv",
        ))
    if quasi_static:
        for n in numbers:
            q = sims[n].quasi_static()
            tid = f"qs-d{n}"
            raw[tid] = q
            tests.append(QuasiStaticTest.new(tid, n, q["time_s"], q["stroke_m"], -q["damper_force_N"], speed_m_s=2.0e-4,
                                             sample_rate_hz=30.0, file=f"qs_d{n}.csv"))
    return tests, raw


def add_noise(tests, noise: dict[str, float], seed: int):
    """Copies of ``tests`` with white Gaussian noise of the given rms per channel (seeded, deterministic).

    Drop strokes get ``stroke_m``, main and aux forces ``force_N``, acceleration
    ``accel_m_s2``; quasi-static forces ``qs_force_N`` (the machine's stroke is exact).
    Noise never pushes a stroke below the format's -1 mm limit (it is 0.05 mm rms).
    """
    from .data import DropTest, QuasiStaticTest

    rng = np.random.Generator(np.random.PCG64(seed))

    def noisy(x, rms):
        x = np.asarray(x, dtype=np.float64)
        return x + rms * rng.standard_normal(x.shape) if rms > 0 else x.copy()

    out = []
    for t in tests:
        if isinstance(t, QuasiStaticTest):
            out.append(dataclasses.replace(t, force_N=noisy(t.force_N, noise["qs_force_N"])))
        elif isinstance(t, DropTest):
            out.append(dataclasses.replace(
                t,
                stroke_m={k: noisy(v, noise["stroke_m"]) for k, v in t.stroke_m.items()},
                main_force_N={k: noisy(v, noise["force_N"]) for k, v in t.main_force_N.items()},
                aux_force_N={k: noisy(v, noise["force_N"]) for k, v in t.aux_force_N.items()},
                accel_m_s2=None if t.accel_m_s2 is None else noisy(t.accel_m_s2, noise["accel_m_s2"]),
            ))
        else:  # pragma: no cover - no other record kinds exist
            raise TypeError(type(t))
    return out


# ----------------------------------------------------------------------------- sensor errors

# Every channel sensor errors may reach; its index names the channel in the PCG64 stream words.
CHANNELS = ("stroke_m", "main_force_N", "aux_force_N", "accel_m_s2", "qs_stroke_m", "qs_force_N")
DROP_CHANNELS = CHANNELS[:4]
COLOURED_CHANNELS = DROP_CHANNELS + ("qs_force_N",)  # the quasi-static machine's stroke is exact
OFFSET_CHANNELS = CHANNELS
GAIN_CHANNELS = ("main_force_N", "aux_force_N", "qs_force_N")
ALIASES = {"force_N": ("main_force_N", "aux_force_N")}
PER_LEG = ("stroke_m", "main_force_N", "aux_force_N", "qs_stroke_m", "qs_force_N")  # accel_m_s2 is the body's
DEFAULT_OFFSET_RMS = {"stroke_m": 1.0e-4, "main_force_N": 20.0, "aux_force_N": 20.0, "accel_m_s2": 0.2,
                      "qs_stroke_m": 2.0e-5, "qs_force_N": 10.0}
DEFAULT_GAIN_RMS = {"main_force_N": 0.01, "aux_force_N": 0.01, "qs_force_N": 0.005}
MIN_STROKE_M = -1.0e-3  # shared/DATA_FORMAT.md: a stroke more than 1 mm beyond full extension is impossible
MAX_ABS_FORCE_N = 1.0e6  # shared/DATA_FORMAT.md: a force beyond 1 MN is impossible
DROP_NYQUIST_HZ = 2500.0  # half the drops' 5 kHz sample rate
MAX_GAIN_RMS = 0.2  # a drawn gain 1 + rms z stays positive beyond 5 sigma
SENSOR_MODEL = "measured = gain * true + offset + drift + hum + pink + white noise (noise_rms)"
_STREAMS = {"drift": 11, "hum": 12, "pink": 13, "offsets": 14, "gains": 15}  # conceal draws from [seed, 7]


def _finite(value, what: str) -> float:
    """``value`` as a finite float, else :class:`LsdjaxError` saying ``what`` it was for."""
    if isinstance(value, bool):
        raise LsdjaxError(f"{what} = {value!r} is not a number")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise LsdjaxError(f"{what} = {value!r} is not a number") from None
    if not math.isfinite(v):
        raise LsdjaxError(f"{what} = {value!r} is not a finite number")
    return v


def _expand(key: str, allowed: Sequence[str], *, legs: bool = False) -> list[str]:
    """Channel keys meant by ``key``: itself, or the channels of an alias (``force_N``), each
    with the ``_k`` leg suffix of ``key`` when ``legs`` allows one; else :class:`LsdjaxError`."""
    key = str(key).strip()
    base, suffix = key, ""
    m = re.fullmatch(r"(.+)_(\d+)", key)
    if legs and key not in allowed and key not in ALIASES and m and int(m.group(2)) >= 1:
        base, suffix = m.group(1), f"_{int(m.group(2))}"
    channels = ALIASES.get(base, (base,))
    allowed_keys = sorted(set(allowed) | {a for a, chs in ALIASES.items() if set(chs) <= set(allowed)})
    if any(c not in allowed for c in channels) or (suffix and any(c not in PER_LEG for c in channels)):
        extra = "; KEY_k (k a damper number >= 1) for one leg of a per-leg channel" if legs else ""
        raise LsdjaxError(f"unknown channel key {key!r}: expected one of {allowed_keys}{extra}")
    return [c + suffix for c in channels]


def _channel_map(mapping, allowed: Sequence[str], what: str, convert, *, legs: bool = False) -> Mapping:
    """A read-only copy of ``mapping`` with aliases expanded and each value passed through
    ``convert(value, label)``; keys are checked against ``allowed`` (:func:`_expand`)."""
    if not isinstance(mapping, Mapping):
        raise LsdjaxError(f"{what}: expected a mapping channel -> value, got {type(mapping).__name__}")
    out = {}
    for key, value in mapping.items():
        try:
            keys = _expand(key, allowed, legs=legs)
        except LsdjaxError as err:
            raise LsdjaxError(f"{what}: {err}") from None
        for k in keys:
            out[k] = convert(value, f"{what} {k}")
    return MappingProxyType(dict(sorted(out.items())))


def _rms(value, what: str) -> float:
    """A finite value >= 0 (an rms, an amplitude, a ratio), else :class:`LsdjaxError` naming ``what``."""
    v = _finite(value, what)
    if v < 0:
        raise LsdjaxError(f"{what} = {v:g} must be >= 0")
    return v


@dataclasses.dataclass(frozen=True)
class Drift:
    """Low-frequency drift of one channel: a stationary AR(1) process.

    ``x[0] = rms e[0]``, ``x[n] = phi x[n-1] + rms sqrt(1 - phi^2) e[n]`` with ``e`` standard
    normal and ``phi = exp(-dt / correlation_time_s)`` for a record sampled every ``dt`` s, so
    its variance is ``rms^2`` at every sample and its autocorrelation at lag ``tau`` s is
    ``exp(-tau / correlation_time_s)``.  ``rms`` is in the channel's units (m, N, m/s^2).
    """

    rms: float
    correlation_time_s: float

    def __post_init__(self):
        """Check and normalise the values (finite rms >= 0, correlation time > 0)."""
        object.__setattr__(self, "rms", _rms(self.rms, "drift rms"))
        tau = _finite(self.correlation_time_s, "drift correlation time")
        if tau <= 0:
            raise LsdjaxError(f"drift correlation time = {tau:g} s must be > 0")
        object.__setattr__(self, "correlation_time_s", tau)


def _drift(value, what: str) -> Drift:
    """``value`` (a :class:`Drift` or ``(rms, correlation_time_s)``) as a :class:`Drift`, errors naming ``what``."""
    if isinstance(value, Drift):
        return value
    try:
        rms, tau = value
    except (TypeError, ValueError):
        raise LsdjaxError(f"{what}: expected Drift(rms, correlation_time_s) or a pair, got {value!r}") from None
    try:
        return Drift(rms, tau)
    except LsdjaxError as err:
        raise LsdjaxError(f"{what}: {err}") from None


@dataclasses.dataclass(frozen=True)
class Hum:
    """Mains hum: ``amplitude[ch] * sum_j r_j sin(2 pi j frequency_hz t + phase_j)`` on each named channel.

    ``amplitude`` maps channel keys (:data:`COLOURED_CHANNELS`, ``force_N`` for both force
    channels) to the fundamental's peak amplitude in the channel's units; ``harmonics`` are the
    amplitude ratios ``r_2, r_3, ...`` of the harmonics to the fundamental (``r_1 = 1``).  The
    phases are uniform on [0, 2 pi), drawn per test, channel, leg and harmonic.  The quasi-static
    force gets hum only when ``qs_force_N`` is named, sampled at its 30 Hz as it is (aliased).
    """

    amplitude: Mapping[str, float]
    frequency_hz: float = 50.0
    harmonics: tuple[float, ...] = ()

    def __post_init__(self):
        """Check and normalise: amplitudes >= 0 on known channels, frequency > 0, ratios >= 0,
        every harmonic below the drops' Nyquist frequency."""
        amp = _channel_map(self.amplitude, COLOURED_CHANNELS, "hum amplitude", _rms)
        if not amp:
            raise LsdjaxError("hum amplitude: name at least one channel")
        object.__setattr__(self, "amplitude", amp)
        f = _finite(self.frequency_hz, "hum frequency_hz")
        if f <= 0:
            raise LsdjaxError(f"hum frequency_hz = {f:g} must be > 0 (mains: 50 or 60)")
        object.__setattr__(self, "frequency_hz", f)
        if isinstance(self.harmonics, (str, bytes)) or not isinstance(self.harmonics, Sequence):
            raise LsdjaxError(f"hum harmonics: expected a sequence of amplitude ratios, got {self.harmonics!r}")
        h = tuple(_rms(r, f"hum harmonic {j + 2} ratio") for j, r in enumerate(self.harmonics))
        object.__setattr__(self, "harmonics", h)
        top = (len(h) + 1) * f
        if top >= DROP_NYQUIST_HZ:
            raise LsdjaxError(f"hum: harmonic {len(h) + 1} at {top:g} Hz is not below the drops' Nyquist frequency "
                              f"{DROP_NYQUIST_HZ:g} Hz")

    @property
    def ratios(self) -> tuple[float, ...]:
        """Amplitude ratios of the fundamental and each harmonic: ``(1.0, r_2, r_3, ...)``."""
        return (1.0,) + self.harmonics


class _TransducerErrors:
    """Shared behaviour of :class:`Offsets` and :class:`Gains` (modes, keys, draws)."""

    MODES: ClassVar[tuple[str, ...]] = ("per-test", "same", "fixed")
    KIND: ClassVar[str] = ""
    CHANNELS: ClassVar[tuple[str, ...]] = ()
    DEFAULT_RMS: ClassVar[dict] = {}
    NEUTRAL: ClassVar[float] = 0.0

    def __post_init__(self):
        """Check the mode and the keys and values; drawn modes fill channels not given with the default rms."""
        if self.mode not in self.MODES:
            raise LsdjaxError(f"{self.KIND} mode {self.mode!r}: expected one of {list(self.MODES)}")
        if self.mode == "fixed":
            values = _channel_map(self.values, self.CHANNELS, f"{self.KIND}", self._check_fixed, legs=True)
        else:
            given = _channel_map(self.values, self.CHANNELS, f"{self.KIND} rms", self._check_rms)
            values = MappingProxyType({**self.DEFAULT_RMS, **given})
        object.__setattr__(self, "values", values)

    def _check_rms(self, value, what: str) -> float:
        """A drawn value's rms: finite and >= 0."""
        return _rms(value, what)

    def _check_fixed(self, value, what: str) -> float:
        """A fixed value: finite."""
        return _finite(value, what)

    def value(self, channel: str, leg: int, test_id: str, seed: int) -> float:
        """The value applied to ``channel`` of leg ``leg`` (0 for the body's acceleration) in test ``test_id``.

        Fixed: ``values["CHANNEL_k"]``, else ``values["CHANNEL"]``, else the neutral value (offset
        0, gain 1).  Drawn: ``neutral + rms * z`` with ``z`` standard normal from the PCG64 stream
        ``[seed, kind, channel index, leg]``, plus the test id's CRC-32 in mode ``"per-test"``.
        """
        if self.mode == "fixed":
            return float(self.values.get(f"{channel}_{leg}", self.values.get(channel, self.NEUTRAL)))
        rng = _stream(seed, self.KIND, channel, leg, test_id if self.mode == "per-test" else None)
        return float(self.NEUTRAL + self.values[channel] * rng.standard_normal())

    def record(self) -> dict:
        """The mode and, for drawn values, the rms per channel (or the fixed values), for truth.toml."""
        key = "values" if self.mode == "fixed" else "rms"
        return {"mode": self.mode, key: dict(self.values)}


@dataclasses.dataclass(frozen=True)
class Offsets(_TransducerErrors):
    """Transducer zero offsets, added to the channel (channel units: m, N, m/s^2).

    ``mode``: ``"per-test"`` (drawn for every test, channel and leg: a rig re-zeroes between
    tests), ``"same"`` (drawn once per channel and leg, the same in every test) or ``"fixed"``.
    ``values``: for drawn modes the rms per channel key (:data:`OFFSET_CHANNELS`, ``force_N``;
    missing keys take :data:`DEFAULT_OFFSET_RMS`, 0 turns a channel off); for ``"fixed"`` the
    offset per channel key or per ``KEY_k`` (leg ``k`` only), 0 where not given.  A fixed
    stroke offset must be above -1 mm (:data:`MIN_STROKE_M`).
    """

    mode: str = "per-test"
    values: Mapping[str, float] = dataclasses.field(default_factory=dict)

    KIND: ClassVar[str] = "offsets"
    CHANNELS: ClassVar[tuple[str, ...]] = OFFSET_CHANNELS
    DEFAULT_RMS: ClassVar[dict] = DEFAULT_OFFSET_RMS
    NEUTRAL: ClassVar[float] = 0.0

    def _check_fixed(self, value, what: str) -> float:
        """A fixed offset: finite, and above -1 mm for a stroke."""
        v = _finite(value, what)
        if "stroke_m" in what and v <= MIN_STROKE_M:
            raise LsdjaxError(f"{what} = {v:g} m would put full extension at or below the format's -1 mm stroke limit")
        return v


@dataclasses.dataclass(frozen=True)
class Gains(_TransducerErrors):
    """Gain factors of the force channels (``main_force_N``, ``aux_force_N``, ``qs_force_N``; ``measured = gain * true``).

    ``mode``: ``"same"`` (drawn once per channel and leg, the same in every test: a
    calibration), ``"per-test"`` or ``"fixed"``.  ``values``: for drawn modes the rms of
    ``gain - 1`` per channel key (missing keys take :data:`DEFAULT_GAIN_RMS`; at most
    :data:`MAX_GAIN_RMS`); for ``"fixed"`` the gain per channel key or ``KEY_k``, 1 where
    not given, > 0.
    """

    mode: str = "same"
    values: Mapping[str, float] = dataclasses.field(default_factory=dict)

    KIND: ClassVar[str] = "gains"
    CHANNELS: ClassVar[tuple[str, ...]] = GAIN_CHANNELS
    DEFAULT_RMS: ClassVar[dict] = DEFAULT_GAIN_RMS
    NEUTRAL: ClassVar[float] = 1.0

    def _check_rms(self, value, what: str) -> float:
        """A gain error's rms: in [0, MAX_GAIN_RMS]."""
        v = _rms(value, what)
        if v > MAX_GAIN_RMS:
            raise LsdjaxError(f"{what} = {v:g}: a gain error rms must be at most {MAX_GAIN_RMS:g}")
        return v

    def _check_fixed(self, value, what: str) -> float:
        """A fixed gain: finite and > 0."""
        v = _finite(value, what)
        if v <= 0:
            raise LsdjaxError(f"{what} = {v:g}: a gain must be > 0")
        return v


@dataclasses.dataclass(frozen=True)
class SensorErrors:
    """Every sensor error beyond white noise a campaign may carry (default: none of it).

    ``drift``: channel key -> :class:`Drift` (or ``(rms, correlation_time_s)``); ``hum``: a
    :class:`Hum` or ``None``; ``pink``: channel key -> rms of 1/f noise; ``offsets``: an
    :class:`Offsets` or ``None``; ``gains``: a :class:`Gains` or ``None``.  Channel keys of
    drift and pink are :data:`COLOURED_CHANNELS` (``force_N`` for both force channels).
    """

    drift: Mapping[str, Drift] = dataclasses.field(default_factory=dict)
    hum: Optional[Hum] = None
    pink: Mapping[str, float] = dataclasses.field(default_factory=dict)
    offsets: Optional[Offsets] = None
    gains: Optional[Gains] = None

    def __post_init__(self):
        """Expand aliases, check every channel key and value, check the types of hum, offsets and gains."""
        object.__setattr__(self, "drift", _channel_map(self.drift, COLOURED_CHANNELS, "drift", _drift))
        object.__setattr__(self, "pink", _channel_map(self.pink, COLOURED_CHANNELS, "pink rms", _rms))
        for name, cls in (("hum", Hum), ("offsets", Offsets), ("gains", Gains)):
            v = getattr(self, name)
            if v is not None and not isinstance(v, cls):
                raise LsdjaxError(f"SensorErrors {name}: expected {cls.__name__} or None, got {type(v).__name__}")

    @property
    def active(self) -> bool:
        """Whether any error is set (an all-default instance leaves a campaign byte-identical)."""
        return bool(self.drift or self.pink) or any(x is not None for x in (self.hum, self.offsets, self.gains))

    def words(self) -> str:
        """What the campaign carries, in words, for the manifest's description (empty when nothing)."""
        parts = []
        if self.drift:
            parts.append(f"low-frequency drift (AR(1)) on {', '.join(self.drift)}")
        if self.hum is not None:
            h = f" with {len(self.hum.harmonics)} harmonic(s)" if self.hum.harmonics else ""
            parts.append(f"mains hum at {self.hum.frequency_hz:g} Hz{h} on {', '.join(self.hum.amplitude)}")
        if self.pink:
            parts.append(f"pink (1/f) noise on {', '.join(self.pink)}")
        if self.offsets is not None:
            how = {"per-test": "drawn per test", "same": "drawn once, the same in every test", "fixed": "fixed"}
            parts.append(f"transducer zero offsets ({how[self.offsets.mode]})")
        if self.gains is not None:
            how = {"per-test": "drawn per test", "same": "drawn once, the same in every test", "fixed": "fixed"}
            parts.append(f"force transducer gain errors ({how[self.gains.mode]})")
        if not parts:
            return ""
        return ("It carries sensor errors beyond white noise: " + "; ".join(parts)
                + "; every value applied is recorded in truth.toml [sensors].")


@dataclasses.dataclass(frozen=True)
class ModelForm:
    """A model-form perturbation of the truth: the campaign is simulated with a model that
    differs slightly from the nominal one a fit uses.

    ``smoothing_factor`` multiplies every smoothing width (the ``*_width_*`` fields of
    :class:`lsdjax.params.Smoothing`; ``minimum_pressure_Pa`` and ``cavitation_volume_scale_m3``
    are a floor and a scale, not widths, and stay); ``rtol``/``atol`` (``None``: the reference
    solver's 1e-6/1e-8) are the drops' solver tolerances (the quasi-static test is integrated
    by :meth:`lsdjax.simulation.Simulation.quasi_static` with its own fixed solver).
    """

    smoothing_factor: float = 1.0
    rtol: Optional[float] = None
    atol: Optional[float] = None

    def __post_init__(self):
        """Check the factor (> 0) and the tolerances (in (0, 1) when given)."""
        f = _finite(self.smoothing_factor, "model form smoothing factor")
        if f <= 0:
            raise LsdjaxError(f"model form smoothing factor = {f:g} must be > 0")
        object.__setattr__(self, "smoothing_factor", f)
        for name in ("rtol", "atol"):
            v = getattr(self, name)
            if v is not None:
                v = _finite(v, f"model form {name}")
                if not 0 < v < 1:
                    raise LsdjaxError(f"model form {name} = {v:g} must be in (0, 1)")
                object.__setattr__(self, name, v)

    @property
    def active(self) -> bool:
        """Whether the model differs from the nominal one at all."""
        return self.smoothing_factor != 1.0 or self.rtol is not None or self.atol is not None

    def solver(self):
        """The drops' :class:`lsdjax.solver.SolverConfig`: the reference one with ``rtol``/``atol`` replaced."""
        from .solver import SolverConfig

        ref = SolverConfig()
        return SolverConfig(rtol=ref.rtol if self.rtol is None else self.rtol, atol=ref.atol if self.atol is None else self.atol)

    def smoothing(self, pset: ParameterSet) -> dict[str, float]:
        """Every :class:`lsdjax.params.Smoothing` field of ``pset`` as simulated (widths scaled)."""
        return {f.name: float(getattr(pset.smoothing, f.name)) * (self.smoothing_factor if "_width_" in f.name else 1.0)
                for f in dataclasses.fields(pset.smoothing)}

    def apply(self, pset: ParameterSet) -> ParameterSet:
        """``pset`` with the smoothing widths scaled (validated; a :class:`LsdjaxError` names the model form)."""
        if self.smoothing_factor == 1.0:
            return pset
        try:
            return pset.replace(smoothing=self.smoothing(pset))
        except LsdjaxError as err:
            raise LsdjaxError(f"model form smoothing factor {self.smoothing_factor:g}: {err}") from None

    def record(self, pset: ParameterSet) -> dict:
        """What ``truth.toml``'s ``[model_form]`` holds: factor, smoothing as simulated, the drops' tolerances."""
        s = self.solver()
        return {"smoothing_factor": self.smoothing_factor, "smoothing": self.smoothing(pset),
                "drop_solver": {"solver": s.solver, "rtol": float(s.rtol), "atol": float(s.atol)},
                "nominal_drop_solver": {"rtol": 1.0e-6, "atol": 1.0e-8},
                "note": "[parameters] holds the nominal set; the campaign was simulated with [model_form]; "
                        "the quasi-static tests keep their own fixed solver"}

    def summary(self) -> str:
        """The settings in a few words, e.g. ``smoothing widths x3, drop solver rtol 1e-05`` (empty when none)."""
        parts = []
        if self.smoothing_factor != 1.0:
            parts.append(f"smoothing widths x{self.smoothing_factor:g}")
        if self.rtol is not None:
            parts.append(f"drop solver rtol {self.rtol:g}")
        if self.atol is not None:
            parts.append(f"drop solver atol {self.atol:g}")
        return ", ".join(parts)

    def words(self) -> str:
        """The perturbation in words, for the manifest's description (empty when none)."""
        if not self.active:
            return ""
        return f"Its truth was simulated with a model-form perturbation ({self.summary()}), recorded in truth.toml [model_form]."


# ----------------------------------------------------------------------------- option strings


def _off(text) -> bool:
    """Whether an option string turns its option off (``""`` or ``none``)."""
    return text is None or str(text).strip() in ("", "none")


def _items(text: str, flag: str, what: str) -> list[tuple[str, str]]:
    """``KEY=VALUE,...`` as (key, value) pairs, else :class:`LsdjaxError` naming ``flag`` and ``text``."""
    out = []
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise LsdjaxError(f"{flag} {text!r}: expected {what}, got {item!r}")
        out.append((key.strip(), value.strip()))
    return out


def _flagged(flag: str, text: str, build):
    """``build()``, a :class:`LsdjaxError` from it re-raised naming ``flag`` and the option string."""
    try:
        return build()
    except LsdjaxError as err:
        raise LsdjaxError(f"{flag} {text!r}: {err}") from None


def parse_drift(text: str) -> dict[str, Drift]:
    """``--drift``: ``none`` or ``KEY=RMS@TAU_S,...`` -> channel key -> :class:`Drift` (aliases expanded)."""
    if _off(text):
        return {}
    pairs = []
    for key, value in _items(text, "--drift", "KEY=RMS@CORRELATION_TIME_S"):
        rms, sep, tau = value.partition("@")
        if not sep:
            raise LsdjaxError(f"--drift {text!r}: {key}={value}: expected RMS@CORRELATION_TIME_S, e.g. 2e-5@0.2")
        pairs.append((key, (rms, tau)))
    return dict(_flagged("--drift", text, lambda: SensorErrors(drift=dict(pairs)).drift))


def parse_hum(text: str) -> Optional[Hum]:
    """``--hum``: ``none`` or ``F:KEY=AMP,...[:harmonics=R2,R3,...]`` -> :class:`Hum`."""
    if _off(text):
        return None
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise LsdjaxError(f"--hum {text!r}: expected FREQUENCY_HZ:KEY=AMPLITUDE,...[:harmonics=RATIO,...]")
    freq = _flagged("--hum", text, lambda: _finite(parts[0].strip(), "frequency"))
    amp = dict(_items(parts[1], "--hum", "KEY=AMPLITUDE"))
    harmonics: tuple = ()
    if len(parts) == 3:
        key, sep, values = parts[2].partition("=")
        if key.strip() != "harmonics" or not sep or not values.strip():
            raise LsdjaxError(f"--hum {text!r}: the third part must be harmonics=RATIO,RATIO,... (ratios to the fundamental)")
        harmonics = tuple(v.strip() for v in values.split(","))
    return _flagged("--hum", text, lambda: Hum(amplitude=amp, frequency_hz=freq, harmonics=harmonics))


def parse_pink(text: str) -> dict[str, float]:
    """``--pink``: ``none`` or ``KEY=RMS,...`` -> channel key -> rms of 1/f noise (aliases expanded)."""
    if _off(text):
        return {}
    pairs = dict(_items(text, "--pink", "KEY=RMS"))
    return dict(_flagged("--pink", text, lambda: SensorErrors(pink=pairs).pink))


def _parse_transducer(text: str, cls, flag: str):
    """``random[-per-test|-same][:KEY=RMS,...]`` or ``KEY=VALUE,...`` -> ``cls`` (:class:`Offsets`, :class:`Gains`)."""
    if _off(text):
        return None
    head, _, rest = text.partition(":")
    modes = {"random": cls().mode, "random-per-test": "per-test", "random-same": "same"}  # plain random: the kind's own default
    if head.strip() in modes:
        values = dict(_items(rest, flag, "KEY=RMS")) if rest.strip() else {}
        return _flagged(flag, text, lambda: cls(mode=modes[head.strip()], values=values))
    if head.strip().startswith("random"):
        raise LsdjaxError(f"{flag} {text!r}: expected random, random-per-test or random-same, then :KEY=RMS,...")
    values = dict(_items(text, flag, "random[-per-test|-same][:KEY=RMS,...] or KEY=VALUE"))
    return _flagged(flag, text, lambda: cls(mode="fixed", values=values))


def parse_offsets(text: str) -> Optional[Offsets]:
    """``--offsets``: ``none``, ``random[-per-test|-same][:KEY=RMS,...]`` or ``KEY[_k]=VALUE,...`` -> :class:`Offsets`."""
    return _parse_transducer(text, Offsets, "--offsets")


def parse_gains(text: str) -> Optional[Gains]:
    """``--gains``: ``none``, ``random[-per-test|-same][:KEY=RMS,...]`` or ``KEY[_k]=GAIN,...`` -> :class:`Gains`."""
    return _parse_transducer(text, Gains, "--gains")


def parse_model_form(text: str) -> Optional[ModelForm]:
    """``--model-form``: ``none`` or ``smoothing=F,rtol=R,atol=A`` (any of them) -> :class:`ModelForm`."""
    if _off(text):
        return None
    kw = {}
    names = {"smoothing": "smoothing_factor", "rtol": "rtol", "atol": "atol"}
    for key, value in _items(text, "--model-form", "smoothing=FACTOR, rtol=R or atol=A"):
        if key not in names:
            raise LsdjaxError(f"--model-form {text!r}: unknown key {key!r}: expected {sorted(names)}")
        kw[names[key]] = value
    return _flagged("--model-form", text, lambda: ModelForm(**kw))


def parse_sensor_errors(*, drift: str = "", hum: str = "", pink: str = "", offsets: str = "",
                        gains: str = "") -> Optional[SensorErrors]:
    """The option strings of ``--drift``, ``--hum``, ``--pink``, ``--offsets``, ``--gains`` as one
    :class:`SensorErrors`, or ``None`` when every one is off."""
    s = SensorErrors(drift=parse_drift(drift), hum=parse_hum(hum), pink=parse_pink(pink), offsets=parse_offsets(offsets),
                     gains=parse_gains(gains))
    return s if s.active else None


# ----------------------------------------------------------------------------- generating and applying


def _stream(seed: int, kind: str, channel: str, leg: int, test_id: Optional[str] = None) -> np.random.Generator:
    """The PCG64 generator of one kind of error on one channel and leg (and test, when ``test_id`` is given)."""
    words = [int(seed), _STREAMS[kind], CHANNELS.index(channel), int(leg)]
    if test_id is not None:
        words.append(zlib.crc32(test_id.encode()))  # a stable number per test id
    return np.random.Generator(np.random.PCG64(words))


def ar1_drift(n: int, dt_s: float, rms: float, correlation_time_s: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` samples (every ``dt_s`` s) of the stationary AR(1) drift of :class:`Drift`, drawn from ``rng``."""
    from scipy.signal import lfilter

    phi = math.exp(-dt_s / correlation_time_s)
    e = rng.standard_normal(n)
    w = rms * math.sqrt(1.0 - phi * phi) * e
    if n:
        w[0] = rms * e[0]  # the first sample from the stationary distribution, so the variance is rms^2 throughout
    return lfilter([1.0], [1.0, -phi], w)


def pink_noise(n: int, rms: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` samples of 1/f noise: white noise from ``rng`` shaped by ``1/sqrt(f)`` in the Fourier
    domain (zero mean), scaled to exactly ``rms`` (zeros when ``rms`` is 0 or ``n < 3``)."""
    e = rng.standard_normal(n)
    if rms == 0 or n < 3:
        return np.zeros(n)
    spec = np.fft.rfft(e)
    f = np.fft.rfftfreq(n)
    spec[0] = 0.0
    spec[1:] /= np.sqrt(f[1:])
    x = np.fft.irfft(spec, n)
    return x * (rms / np.sqrt(np.mean(x * x)))


def hum_signal(time_s, frequency_hz: float, amplitude: float, ratios: Sequence[float], phases_rad: Sequence[float]) -> np.ndarray:
    """``amplitude * sum_j ratios[j] sin(2 pi (j+1) frequency_hz t + phases_rad[j])`` at ``time_s``."""
    t = np.asarray(time_s, dtype=np.float64)
    out = np.zeros_like(t)
    for j, (r, p) in enumerate(zip(ratios, phases_rad)):
        out += r * np.sin(2.0 * np.pi * (j + 1) * frequency_hz * t + p)
    return amplitude * out


def _alias_hz(frequency_hz: float, sample_rate_hz: float) -> float:
    """Where a sinusoid of ``frequency_hz`` appears when sampled at ``sample_rate_hz`` (0 .. rate/2)."""
    return float(abs(frequency_hz - sample_rate_hz * round(frequency_hz / sample_rate_hz)))


def _slots(t) -> list[tuple[str, int, str]]:
    """``(channel key, leg, column name)`` of every channel of record ``t`` sensor errors may reach
    (leg 0 for the body's acceleration; a quasi-static test's leg is its damper)."""
    from .data import QuasiStaticTest

    if isinstance(t, QuasiStaticTest):
        return [("qs_stroke_m", t.damper, "stroke_m"), ("qs_force_N", t.damper, "force_N")]
    out = [(ch, k, f"{ch}_{k}") for ch in ("stroke_m", "main_force_N", "aux_force_N") for k in sorted(getattr(t, ch))]
    if t.accel_m_s2 is not None:
        out.append(("accel_m_s2", 0, "accel_m_s2"))
    return out


def _get(t, channel: str, leg: int) -> np.ndarray:
    """The array of ``channel`` (a :data:`CHANNELS` key) of leg ``leg`` in record ``t``."""
    if channel == "qs_stroke_m":
        return t.stroke_m
    if channel == "qs_force_N":
        return t.force_N
    if channel == "accel_m_s2":
        return t.accel_m_s2
    return getattr(t, channel)[leg]


def _with(t, arrays: dict[tuple[str, int], np.ndarray]):
    """A copy of record ``t`` with the arrays of ``arrays`` (keyed ``(channel, leg)``) replaced."""
    from .data import QuasiStaticTest

    if isinstance(t, QuasiStaticTest):
        return dataclasses.replace(t, stroke_m=arrays[("qs_stroke_m", t.damper)], force_N=arrays[("qs_force_N", t.damper)])
    kw = {ch: {k: arrays[(ch, k)] for k in getattr(t, ch)} for ch in ("stroke_m", "main_force_N", "aux_force_N")}
    if t.accel_m_s2 is not None:
        kw["accel_m_s2"] = arrays[("accel_m_s2", 0)]
    return dataclasses.replace(t, **kw)


def add_sensor_errors(tests, sensors: SensorErrors, seed: int):
    """Copies of ``tests`` with the sensor errors of ``sensors`` applied (seeded, deterministic), and their record.

    Each sample becomes ``gain * true + offset + drift + hum + pink`` (white noise is
    :func:`add_noise`'s, added after); a term that is not set is not applied at all, so such
    channels stay bit for bit as they were.  Every kind draws from its own PCG64 stream per
    channel, leg and test (:func:`_stream`), so one channel's draws do not depend on which
    other options or channels are set.  Returns ``(tests, record)``; ``record`` is what
    ``truth.toml``'s ``[sensors]`` holds: the model, drift parameters and AR(1) ``phi`` per
    test, hum frequency, ratios, amplitudes and the phases per test and column (and the
    quasi-static alias frequencies), pink rms, and for offsets and gains the mode, the rms or
    fixed values and every value applied per test and column (``applied.TEST.COLUMN``).
    """
    _check_seed(seed)
    if not isinstance(sensors, SensorErrors):
        raise LsdjaxError(f"sensors: expected SensorErrors, got {type(sensors).__name__}")
    record: dict = {"model": SENSOR_MODEL}
    drift = {ch: {"rms": d.rms, "correlation_time_s": d.correlation_time_s, "phi": {}} for ch, d in sensors.drift.items()}
    hum = sensors.hum
    phases: dict = {}
    applied: dict = {"offsets": {}, "gains": {}}
    qs_rates: set = set()  # the quasi-static sample rates hum reached (for its alias frequencies)
    out = []
    for t in tests:
        arrays = {}
        dt_s = 1.0 / float(t.sample_rate_hz)
        for ch, leg, col in _slots(t):
            y = np.asarray(_get(t, ch, leg), dtype=np.float64)
            n = y.shape[0]
            if sensors.gains is not None and ch in GAIN_CHANNELS:
                g = sensors.gains.value(ch, leg, t.id, seed)
                applied["gains"].setdefault(t.id, {})[col] = g
                y = g * y
            if sensors.offsets is not None:
                o = sensors.offsets.value(ch, leg, t.id, seed)
                applied["offsets"].setdefault(t.id, {})[col] = o
                y = y + o
            if ch in sensors.drift:
                d = sensors.drift[ch]
                y = y + ar1_drift(n, dt_s, d.rms, d.correlation_time_s, _stream(seed, "drift", ch, leg, t.id))
                drift[ch]["phi"][t.id] = math.exp(-dt_s / d.correlation_time_s)
            if hum is not None and ch in hum.amplitude:
                p = _stream(seed, "hum", ch, leg, t.id).uniform(0.0, 2.0 * np.pi, len(hum.ratios))
                phases.setdefault(t.id, {})[col] = [float(v) for v in p]
                if ch == "qs_force_N":
                    qs_rates.add(float(t.sample_rate_hz))
                y = y + hum_signal(t.time_s, hum.frequency_hz, hum.amplitude[ch], hum.ratios, p)
            if ch in sensors.pink:
                y = y + pink_noise(n, sensors.pink[ch], _stream(seed, "pink", ch, leg, t.id))
            arrays[(ch, leg)] = y
        out.append(_with(t, arrays))
    if drift:
        record["drift"] = drift
    if hum is not None:
        record["hum"] = {"frequency_hz": hum.frequency_hz, "harmonic_ratios": list(hum.harmonics),
                         "amplitude": dict(hum.amplitude), "phase_rad": phases,
                         "phase_note": "per test and column: phases of the fundamental, then each harmonic"}
        for rate in sorted(qs_rates):
            record["hum"].setdefault("quasi_static_alias_hz", {})[f"{rate:g}"] = [
                _alias_hz((j + 1) * hum.frequency_hz, rate) for j in range(len(hum.ratios))]
    if sensors.pink:
        record["pink"] = {"rms": dict(sensors.pink), "method": "white Gaussian noise shaped by 1/sqrt(f) (FFT), "
                                                              "mean removed, scaled to exactly rms per record"}
    for kind in ("offsets", "gains"):
        spec = getattr(sensors, kind)
        if spec is not None:
            record[kind] = {**spec.record(), "applied": applied[kind]}
    return out, record


def _check_limits(tests, sensors: SensorErrors) -> None:
    """Refuse (:class:`LsdjaxError`, naming the options) a stroke that sensor errors pushed below the
    format's -1 mm limit, or a force beyond its 1 MN, before the writer would refuse the file."""
    flags = [f for f, on in (("--offsets", sensors.offsets is not None), ("--gains", sensors.gains is not None),
                             ("--drift", bool(sensors.drift)), ("--hum", sensors.hum is not None),
                             ("--pink", bool(sensors.pink))) if on]
    for t in tests:
        for ch, leg, col in _slots(t):
            x = np.asarray(_get(t, ch, leg))
            if ch in ("stroke_m", "qs_stroke_m"):
                i = int(np.argmin(x))
                if x[i] < MIN_STROKE_M:
                    raise LsdjaxError(f"{' / '.join(f for f in flags if f != '--gains')}: test {t.id} column {col} reaches "
                                      f"a stroke of {float(x[i]):.6g} m at t = {float(t.time_s[i]):g} s, below the format's "
                                      "-1 mm limit; use smaller stroke errors or another --seed (strokes are never clipped)")
            elif "force_N" in ch:
                i = int(np.argmax(np.abs(x)))
                if abs(x[i]) > MAX_ABS_FORCE_N:
                    raise LsdjaxError(f"{' / '.join(flags)}: test {t.id} column {col} reaches a force of {float(x[i]):.6g} N "
                                      f"at t = {float(t.time_s[i]):g} s, beyond the format's 1 MN limit")


def truth_document(pset: ParameterSet, legs, noise, seed, conditions, effects: Sequence[Effect], config: str, *,
                   sensors: Optional[dict] = None, model_form: Optional[dict] = None) -> dict:
    """What ``truth.toml`` holds: the parameter set (lsd-params/1 layout), noise, seed, effects;
    and ``sensors`` (:func:`add_sensor_errors`' record) and ``model_form`` (:meth:`ModelForm.record`)
    only when given, so a campaign without them keeps its bytes."""
    doc = parameter_set_to_toml(pset)
    doc.pop("format")
    out = {
        "format": "lsd-truth/1",
        "generator": f"lsdjax.synth {__version__}",
        "config": config,
        "seed": int(seed),
        "legs": [str(l) for l in legs],
        "conditions": {str(c): {"drop_height_m": CONDITIONS[c]} for c in conditions},
        "noise_rms": dict(noise),
        "effects": [_effect_record(e) for e in effects],
        "parameters": doc,
    }
    if sensors is not None:
        out["sensors"] = sensors
    if model_form is not None:
        out["model_form"] = model_form
    return out


def series_mean_differences(campaign, twin) -> dict:
    """``{test id: {series: mean}}`` of ``campaign``'s drop series less ``twin``'s, over each record.

    ``twin``: the same campaign (same seed) made without some sensor errors, e.g. without drift,
    hum and pink noise; the same seed draws the same white noise, so the difference is exactly what
    those errors added, and its mean is what they add to the record's zero (drift slower than the
    record is an offset to the data, docs/noise.md).  Series are named ``CHANNEL_LEG`` and
    ``accel_m_s2``, as truth.toml's ``[sensors]`` tables name them.  Both are dataset folders."""
    from .data import load_dataset

    other = {t.id: t for t in load_dataset(campaign).drops()}
    out = {}
    for t in load_dataset(twin).drops():
        c = other[t.id]
        out[t.id] = {f"{ch}_{leg}": float(np.mean(getattr(c, ch)[leg] - getattr(t, ch)[leg]))
                     for ch in ("stroke_m", "main_force_N", "aux_force_N") for leg in t.stroke_m}
        out[t.id]["accel_m_s2"] = float(np.mean(c.accel_m_s2 - t.accel_m_s2))
    return out


def make_campaign(out_dir, *, config=None, noise=None, seed: int = 0, damper_effects=(), landing_effects=(),
                  conceal: Optional[dict] = None, name: str = "lsdjax-synthetic-campaign", overwrite: bool = False,
                  description: str = "", sensors: Optional[SensorErrors] = None, model_form: Optional[ModelForm] = None):
    """Simulate, add sensor errors and noise and write a full synthetic campaign; return its path.

    ``out_dir`` is checked before anything is simulated (:func:`lsdjax.data.check_target`:
    an existing folder needs ``overwrite`` and is replaced only if it holds a synthetic dataset
    and nothing else; its parent must exist), and so are the parameter file, ``seed``,
    ``sensors`` and ``model_form``.  ``sensors`` (:class:`SensorErrors`: drift, hum, pink noise,
    offsets, gains) are applied before the white noise (:func:`add_sensor_errors`);
    ``model_form`` (:class:`ModelForm`) changes the model the truth is simulated with.  Both
    default to none, and a campaign without them is byte for byte what it was before they
    existed; with them, ``truth.toml`` gains ``[sensors]`` / ``[model_form]`` and the
    description says in words what the campaign carries.  A stroke the sensor errors push
    below -1 mm, or a force beyond 1 MN, raises :class:`LsdjaxError` before anything is written.
    """
    from .data import write_dataset
    from .data import check_target

    cfg = Path(config) if config else default_config_path()
    pset = load_parameter_set(cfg)
    _check_seed(seed)
    if sensors is not None and not isinstance(sensors, SensorErrors):
        raise LsdjaxError(f"sensors: expected SensorErrors or None, got {type(sensors).__name__}")
    if model_form is not None and not isinstance(model_form, ModelForm):
        raise LsdjaxError(f"model_form: expected ModelForm or None, got {type(model_form).__name__}")
    sensors = sensors if sensors is not None and sensors.active else None
    model_form = model_form if model_form is not None and model_form.active else None
    sim_pset = pset if model_form is None else model_form.apply(pset)
    check_target(out_dir, overwrite=overwrite)
    legs = sorted(pset.dampers) or ["mean"] * 4
    noise = dict(DEFAULT_NOISE) if noise is None else noise
    try:
        tests, _ = simulate_campaign(sim_pset, legs, damper_effects=damper_effects, landing_effects=landing_effects,
                                     conceal=conceal, solver=None if model_form is None else model_form.solver())
    except LsdjaxError as err:
        if model_form is None:
            raise
        raise LsdjaxError(f"--model-form ({model_form.summary()}): {err}") from None
    sensor_record = None
    if sensors is not None:
        tests, sensor_record = add_sensor_errors(tests, sensors, seed)
    noisy = add_noise(tests, noise, seed)
    if sensors is not None:
        _check_limits(noisy, sensors)
    effects = list(damper_effects) + list(landing_effects) + list((conceal or {}).items())
    if effects:
        description = ("It may carry physical effects beyond the paper's model; what it carries is recorded in truth.toml "
                       "only. " + description)
    carries = " ".join(w for w in (sensors.words() if sensors else "", model_form.words() if model_form else "") if w)
    if carries:
        description = carries + " " + description
    desc = ("SYNTHETIC test campaign made by lsdjax.synth: quasi-static tests of dampers "
            f"{', '.join(map(str, legs))} and drops from 0.04 m and 0.10 m with each leg's own damper, "
            f"sensor noise {noise}, seed {seed}. Not a measurement. " + description).strip()
    cfg_label = cfg.name if cfg == default_config_path() else str(cfg)
    truth = truth_document(pset, legs, noise, seed, (1, 2), effects, cfg_label, sensors=sensor_record,
                           model_form=None if model_form is None else model_form.record(pset))
    return write_dataset(out_dir, name, desc, noisy, synthetic=True, overwrite=overwrite, truth=truth,
                         extra_manifest={"generator": f"lsdjax.synth {__version__}"})


def main(argv=None) -> int:
    """The command line (``python -m lsdjax.synth``); returns the exit status (2 for a refused option)."""
    ap = argparse.ArgumentParser(prog="python -m lsdjax.synth", description="Write a synthetic test campaign in the exchange format.")
    ap.add_argument("--out", required=True, help="output dataset folder")
    ap.add_argument("--config", default=None, help="parameter file (lsd-params/1), default configs/paper.toml")
    ap.add_argument("--noise", default="default", help="default | none | e.g. stroke_m=5e-5,force_N=10,accel_m_s2=0.5,qs_force_N=5")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--conceal", default="", help="catalogue effects to conceal: NAME[:param=value;...][,NAME...] "
                    "(amplitudes not given are drawn from the catalogue's ranges with --seed)")
    ap.add_argument("--drift", default="", help="AR(1) drift: KEY=RMS@CORRELATION_TIME_S,... "
                    "e.g. stroke_m=2e-5@0.2,force_N=5@0.1 "
                    "(keys stroke_m, main_force_N, aux_force_N, force_N, accel_m_s2, qs_force_N)")
    ap.add_argument("--hum", default="", help="mains hum: FREQUENCY_HZ:KEY=AMPLITUDE,...[:harmonics=RATIO,...] "
                    "e.g. 50:force_N=8,accel_m_s2=0.3:harmonics=0.3,0.1 (quasi-static force only if qs_force_N is named)")
    ap.add_argument("--pink", default="", help="1/f noise: KEY=RMS,... e.g. force_N=3,stroke_m=1e-5")
    ap.add_argument("--offsets", default="", help="zero offsets: random[-per-test|-same][:KEY=RMS,...] or KEY[_k]=VALUE,... "
                    "(random: drawn per test, default rms in lsdjax.synth.DEFAULT_OFFSET_RMS)")
    ap.add_argument("--gains", default="", help="force gains: random[-per-test|-same][:KEY=RMS,...] or KEY[_k]=GAIN,... "
                    "(random: drawn once, the same in every test; 1 + rms z)")
    ap.add_argument("--model-form", default="", help="simulate the truth with smoothing widths x FACTOR and/or other drop "
                    "solver tolerances: smoothing=FACTOR,rtol=R,atol=A")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace an earlier synthetic dataset in --out (never measured data, never other files)")
    args = ap.parse_args(argv)
    from ._cli import run_cli

    message = lambda text: print(text, file=sys.stderr)  # noqa: E731
    return run_cli(lambda: _run(args), "lsdjax.synth", message, interrupted="interrupted: nothing was written")


def _run(args) -> int:
    """Check every option, then ``--out``, then simulate and write the campaign; returns 0."""
    from ._cli import check_dataset_out, enable_compilation_cache, load_parameter_set_arg

    # every option first, then --out, and only then the simulation (which takes seconds)
    seed = _check_seed(args.seed, "--seed")
    noise = parse_noise(args.noise)
    conceal = parse_conceal(args.conceal, seed) if args.conceal else None
    sensors = parse_sensor_errors(drift=args.drift, hum=args.hum, pink=args.pink, offsets=args.offsets, gains=args.gains)
    model_form = parse_model_form(args.model_form)
    if args.config:
        load_parameter_set_arg(Path(args.config), "--config")
    out = check_dataset_out(args.out, args.overwrite, "--out")
    enable_compilation_cache()  # a second run with the same shapes loads its compiled solves instead of recompiling
    path = make_campaign(out, config=args.config, noise=noise, seed=seed, overwrite=args.overwrite, conceal=conceal,
                         sensors=sensors, model_form=model_form)
    print(f"wrote SYNTHETIC campaign {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
