"""Locate a model/recording mismatch and describe it in numbers (numpy only): the entry point.

Given, for every recorded channel of every test, the measured signal and the
model's prediction of it (a :class:`ChannelResidual`), :func:`locate` answers
*where* the model is wrong, with numbers rather than a single cost value:

* **how much** -- the relative RMS error ``rrms`` and, more telling, the
  *excess*: residual rms divided by the channel's white-noise floor
  (:func:`noise_rms` of the measured signal).  A perfect model leaves only
  sensor noise, ``excess ~ 1``; a residual "clearly above noise" has
  ``excess > threshold`` (1.5 by default).
* **when** -- the share of the residual energy *in excess of the noise* that
  falls in each phase of the drop (:func:`detect_phases`: free fall, impact,
  compression, rebound, settling), and the residual rms / noise per phase.
* **at which frequency** -- the residual's power spectral density against the
  flat noise floor ``2 sigma^2 / fs`` and against the measured signal's
  spectrum: the spectral peak and the band where the residual's amplitude
  spectral density exceeds 3x that of the noise floor.
* **in which state** -- the residual binned against each state supplied
  (stroke, velocity, force, ...): 8 equal-count (quantile) bins, the bin with
  the largest residual rms, the correlation of residual and state, and for a
  velocity the split into compression (velocity > 0) and extension
  (velocity < 0).
* **which pattern across channels** -- which channel families carry
  significant excess ("stroke and force together", "acceleration only",
  "aux force only", ...), drops only vs quasi-static too, one leg vs all legs,
  and how the mismatch grows from one landing condition to the next.

Conventions: the residual is ``measured - model``; time in s; a velocity
state is recognised by ``"velocity"`` in its name and is positive in
compression (stroke increasing).  No JAX here: the module takes numpy arrays
(anything ``np.asarray`` accepts) and returns dataclasses of floats.

This module holds :func:`locate`, its input :class:`ChannelResidual` and its result
:class:`Located`; the pieces live in private modules it imports (one way, nothing imports
back): :mod:`._noise` (noise floor), :mod:`._phases` (phase detection), :mod:`._spectra`
(residual spectrum), :mod:`._statistics` (per-channel records and statistics), :mod:`._prose`
(sentences and cross-channel patterns) and :mod:`._figures` (mismatch map, spectra figure).
Their public names (and :data:`BAND_FACTOR`) are re-exported here, so ``_locate.noise_rms``
and the like keep working.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._figures import mismatch_map_figure, spectra_figure
from ._noise import noise_rms
from ._phases import PHASE_NAMES, Phase, detect_phases, detect_quasi_static_phases
from ._prose import _channel_sentence, _corr_state, _fmt_range, _patterns, _top_state, _x
from ._spectra import BAND_FACTOR, SpectrumStat, _spectrum_stat, residual_spectrum
from ._statistics import (
    ChannelFinding,
    PhaseStat,
    StateBin,
    StateStat,
    _label,
    _phase_stats,
    _sort_key,
    _state_stat,
)

__all__ = [
    "PHASE_NAMES",
    "Phase",
    "ChannelResidual",
    "PhaseStat",
    "StateBin",
    "StateStat",
    "SpectrumStat",
    "ChannelFinding",
    "Located",
    "noise_rms",
    "detect_phases",
    "detect_quasi_static_phases",
    "residual_spectrum",
    "locate",
    "mismatch_map_figure",
    "spectra_figure",
]


@dataclass
class ChannelResidual:
    """Measured and modelled signal of one channel of one test.

    ``test``: the test id ("drop-c1", "qs-d2"); ``kind``: "drop" or
    "quasi_static"; ``condition``: landing condition of a drop (None for a
    quasi-static test); ``damper``: damper/leg number (None for the body
    acceleration); ``channel``: "stroke_m", "main_force_N", "aux_force_N",
    "accel_m_s2" or "qs_force_N"; ``time_s``, ``measured``, ``model``: arrays
    of one length; ``states``: name -> array of that length (model or
    measured states along the record, e.g. "stroke_m", "velocity_m_s",
    "main_force_N", "penetration_m") against which the residual is binned;
    may be empty.  The residual is ``measured - model``.  ``noise``: the channel's
    :class:`lsdjax.data.ChannelNoise` when one was modelled (its total rms is the noise level the
    residual is compared with, its spectrum the floor); else the white level of ``measured``.
    """

    test: str
    kind: str
    condition: int | None
    damper: int | None
    channel: str
    time_s: Any
    measured: Any
    model: Any
    states: Mapping[str, Any] = field(default_factory=dict)
    noise: Any = None

    def __post_init__(self) -> None:
        self.time_s = np.asarray(self.time_s, dtype=np.float64).ravel()
        self.measured = np.asarray(self.measured, dtype=np.float64).ravel()
        self.model = np.asarray(self.model, dtype=np.float64).ravel()
        n = self.time_s.size
        if self.measured.size != n or self.model.size != n:
            raise ValueError(
                f"{self.label}: time_s, measured and model must have one length "
                f"(got {n}, {self.measured.size}, {self.model.size})"
            )
        if n < 8:
            raise ValueError(f"{self.label}: need at least 8 samples, got {n}")
        for name, a in (("time_s", self.time_s), ("measured", self.measured), ("model", self.model)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{self.label}: {name} holds NaN or infinity")
        states = {}
        for k, v in dict(self.states or {}).items():
            a = np.asarray(v, dtype=np.float64).ravel()
            if a.size != n:
                raise ValueError(f"{self.label}: state {k!r} has {a.size} samples, time_s has {n}")
            states[str(k)] = a
        self.states = states

    @property
    def residual(self) -> np.ndarray:
        return self.measured - self.model

    @property
    def label(self) -> str:
        return _label(self.test, self.channel, self.damper)


def _clean(v: Any) -> Any:
    """Plain TOML-able python values: no None (dropped), no NaN (dropped), numpy scalars unwrapped."""
    if isinstance(v, Mapping):
        out = {}
        for k, x in v.items():
            c = _clean(x)
            if c is not None:
                out[str(k)] = c
        return out
    if isinstance(v, (list, tuple)):
        return [c for c in (_clean(x) for x in v) if c is not None]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return None if math.isnan(f) else f
    if v is None:
        return None
    if hasattr(v, "__dataclass_fields__"):
        return _clean({k: getattr(v, k) for k in v.__dataclass_fields__})
    return str(v)


@dataclass
class Located:
    """Result of :func:`locate`.

    ``channels``: one :class:`ChannelFinding` per residual, ordered by excess (largest first);
    ``findings``: sentences with numbers, most important first, the last one saying how much
    of the rest stays at the noise floor ("... no mismatch located" when nothing stands out);
    ``patterns``: the cross-channel classification (keys ``drop_channels``, ``drop_tests``,
    ``scope``, ``legs``, ``conditions``, ``quasi_static``, ``leading``; only those that apply);
    ``threshold``: the excess above which a channel counts as significant.
    """

    channels: list[ChannelFinding]
    findings: list[str]
    patterns: dict[str, str]
    threshold: float

    @property
    def significant(self) -> list[ChannelFinding]:
        return [c for c in self.channels if c.significant]

    def channel(self, test: str, channel: str, damper: int | None = None) -> ChannelFinding:
        for c in self.channels:
            if c.test == test and c.channel == channel and c.damper == damper:
                return c
        raise KeyError(_label(test, channel, damper))

    def to_dict(self) -> dict[str, Any]:
        """Plain python types for a TOML file (floats, ints, bools, str, lists, dicts; no None:
        an absent damper/condition/band is omitted; an infinite excess stays ``inf``, which TOML holds)."""
        chans = []
        for c in self.channels:
            d = _clean(c)
            d["label"] = c.label
            d["mismatch_rms"] = c.mismatch_rms
            if c.dominant_phase is None:
                d["dominant_phase"] = "none"
            chans.append(d)
        return _clean(
            {
                "threshold": self.threshold,
                "findings": list(self.findings),
                "patterns": dict(self.patterns),
                "channels": chans,
            }
        )

    def summary_table(self) -> str:
        """Markdown table, one row per channel, largest excess first."""
        head = (
            "| test | channel | damper | rrms % | noise rms | excess | dominant phase (share) "
            "| peak Hz (x floor) | band > 3x floor Hz | largest in state bin | corr |"
        )
        rows = [head, "|" + "---|" * 11]
        for c in self.channels:
            dom = "-"
            if c.significant and c.dominant_phase is not None:
                p = c.phase(c.dominant_phase)
                dom = f"{c.dominant_phase} ({100 * p.excess_energy_fraction:.0f}%)"
            sp = c.spectrum
            peak = f"{sp.peak_hz:.1f} ({sp.peak_ratio:.1f}x)"
            band = f"{sp.band_lo_hz:.1f}-{sp.band_hi_hz:.1f}" if sp.significant else "-"
            st, corr = "-", "-"
            top = _top_state(c)
            if top is not None:
                st = f"{top.name} {_fmt_range(top.name, top.top.lo, top.top.hi)} ({top.top.excess:.1f}x)"
            cs = _corr_state(c)
            if cs is not None:
                corr = f"{cs.name} {cs.corr:+.2f}"
            mark = "**" if c.significant else ""
            rows.append(
                f"| {c.test} | {c.channel} | {'body' if c.damper is None else c.damper} | {100 * c.rrms:.2f} "
                f"| {c.noise_rms:.3g} | {mark}{c.excess:.2f}{mark} | {dom} | {peak} | {band} | {st} | {corr} |"
            )
        return "\n".join(rows) + "\n"


def _channel_finding(
    res: ChannelResidual, phases: Sequence[Phase] | None, threshold: float, nbins: int, smooth_bins: int
) -> ChannelFinding:
    t, m = res.time_s, res.measured
    r = res.residual
    n = r.size
    fs = 1.0 / float(np.median(np.diff(t)))
    sigma = res.noise.total_rms if res.noise is not None else noise_rms(m)
    den = float(np.dot(m, m))
    rr = math.sqrt(float(np.dot(r, r)) / den) if den > 0 else math.inf
    rms = math.sqrt(float(np.dot(r, r)) / n)
    excess = rms / sigma if sigma > 0 else (math.inf if rms > 0 else 0.0)
    if not phases:
        phases = [Phase("record", float(t[0]), float(t[-1]))]
    pst = _phase_stats(t, r, sigma, phases)
    dom = None
    if any(p.excess_energy_fraction > 0 for p in pst):
        dom = max(pst, key=lambda p: p.excess_energy_fraction).name
    states = [st for k, v in res.states.items() if (st := _state_stat(k, v, r, sigma, nbins)) is not None]
    return ChannelFinding(
        test=res.test,
        kind=res.kind,
        condition=res.condition,
        damper=res.damper,
        channel=res.channel,
        n=n,
        sample_rate_hz=fs,
        rrms=rr,
        residual_rms=rms,
        residual_mean=float(np.mean(r)),
        noise_rms=sigma,
        excess=excess,
        significant=bool(excess > threshold),
        phases=pst,
        dominant_phase=dom,
        spectrum=_spectrum_stat(r, m, fs, sigma, smooth_bins, res.noise),
        states=states,
    )


def locate(
    residuals: Sequence[ChannelResidual],
    phases: Mapping[str, Sequence[Phase]] | None = None,
    *,
    threshold: float = 1.5,
    nbins: int = 8,
    smooth_bins: int = 9,
    max_channel_sentences: int = 8,
) -> Located:
    """Locate the mismatch between model and recordings.

    For every :class:`ChannelResidual` (residual ``r = measured - model``):

    * ``rrms = sqrt(sum r^2 / sum measured^2)``; ``noise_rms`` = :func:`noise_rms` of the
      measured signal; ``excess = rms(r) / noise_rms`` (``significant`` when > ``threshold``);
    * per phase of ``phases[test]`` (a test without phases gets one phase ``"record"``): the
      share of ``sum r^2`` and of the energy above the noise (``sum r^2 - n sigma^2`` clipped
      at 0), and rms(r)/noise in the phase; ``dominant_phase`` holds the largest share of the
      excess energy.  Samples outside every phase count in no phase;
    * the spectrum (:class:`SpectrumStat`): Tukey-windowed periodogram averaged over
      ``smooth_bins`` raw bins, against the flat noise floor ``2 sigma^2 / fs`` and the measured
      signal's spectrum; peak refined on a 16x zero-padded periodogram;
    * per state: ``nbins`` equal-count bins, the bin with the largest rms, the correlation, and
      the compression / extension split for a velocity.

    Across channels (:attr:`Located.patterns`): which channel families of the drops carry
    significant excess, in which drops, which legs, drops only vs quasi-static too, and the
    mismatch rms (``sqrt(rms^2 - sigma^2)``) of the higher conditions relative to the lowest on
    the channels significant in any condition.

    ``findings``: (1) the channel with the largest excess, with its phase, spectral peak,
    state bin and correlations, followed by where else it is found and the pattern
    ("...: a drops-only, acceleration-led mismatch (acceleration only)"); (2) the pattern
    sentences (drops; quasi-static tests); (3) the other significant channels by decreasing
    excess, at most ``max_channel_sentences`` in all, the rest listed by label and excess;
    (4) a last sentence on the channels at the noise floor, or, when no channel is
    significant, "all residuals within X.Xx the noise floor: no mismatch located".
    """
    if not residuals:
        raise ValueError("locate: no residuals given")
    phases = dict(phases or {})
    chs = [
        _channel_finding(r, phases.get(r.test), threshold, nbins, smooth_bins) for r in residuals
    ]
    chs.sort(key=lambda c: (-c.excess, _sort_key(c)))
    pat, pat_sentences, clause = _patterns(chs)
    sig = [c for c in chs if c.significant]
    rest = [c for c in chs if not c.significant]
    findings: list[str] = []
    if sig:
        lead = sig[0]
        head = _channel_sentence(lead)
        tail = ", ".join(v for k, v in clause.items() if k in ("where", "other"))
        head += ("; " + tail if tail else "") + ": " + clause["what"] + "."
        findings.append(head)
        findings.extend(pat_sentences)
        for c in sig[1:max_channel_sentences]:
            findings.append(_channel_sentence(c) + ".")
        more = sig[max_channel_sentences:]
        if more:
            findings.append(
                f"{len(more)} more channels above {threshold:g}x the noise floor: "
                + "; ".join(f"{c.label} {_x(c.excess)}x" for c in more)
                + "."
            )
        if rest:
            mx = max(c.excess for c in rest)
            findings.append(f"The other {len(rest)} channels are within {mx:.1f}x the noise floor.")
    else:
        mx = max(c.excess for c in chs)
        findings.append(f"all residuals within {mx:.1f}x the noise floor: no mismatch located")
    return Located(channels=chs, findings=findings, patterns=pat, threshold=float(threshold))
