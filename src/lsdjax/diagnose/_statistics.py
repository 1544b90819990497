"""Per-channel statistics of a residual: per phase and against the states (numpy only).

The records :func:`._locate.locate` returns for each channel (:class:`ChannelFinding` with its
:class:`PhaseStat`, :class:`StateStat` and :class:`StateBin` entries), the channel vocabulary
(families and the order channels are listed in), and the functions that compute the residual's
share per phase and its binned rms and correlation against a state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ._phases import Phase
from ._spectra import SpectrumStat

__all__ = ["PhaseStat", "StateBin", "StateStat", "ChannelFinding"]

#: Channel name -> the family used in the cross-channel patterns.
_FAMILY = {
    "stroke_m": "stroke",
    "main_force_N": "main force",
    "aux_force_N": "aux force",
    "accel_m_s2": "acceleration",
    "qs_force_N": "quasi-static force",
}
_FAMILY_ORDER = ("stroke", "main force", "aux force", "acceleration", "quasi-static force")
_CHANNEL_ORDER = ("stroke_m", "main_force_N", "aux_force_N", "accel_m_s2", "qs_force_N")
_KIND_ORDER = ("drop", "quasi_static")


def _label(test: str, channel: str, damper: int | None) -> str:
    return f"{test} {channel} ({'body' if damper is None else f'damper {damper}'})"


@dataclass
class PhaseStat:
    """Residual in one phase: ``energy_fraction`` of sum r^2, ``excess_energy_fraction`` of the
    energy above the noise (``sum r^2 - n sigma^2``, clipped at 0, over its positive total) and
    ``excess`` = rms of the residual in the phase / noise floor."""

    name: str
    t0_s: float
    t1_s: float
    n: int
    energy_fraction: float
    excess_energy_fraction: float
    excess: float


@dataclass
class StateBin:
    """One equal-count bin of a state: range ``[lo, hi]``, ``n`` samples, residual rms, mean and rms/noise."""

    lo: float
    hi: float
    n: int
    rms: float
    mean: float
    excess: float


@dataclass
class StateStat:
    """Residual against one state: Pearson correlation ``corr``, the quantile ``bins`` and the
    index ``top_bin`` of the bin with the largest residual rms.  For a velocity state
    (compression positive) also the residual rms/noise and correlation with velocity over
    compression (v > 0) and extension (v < 0) samples; None otherwise or when too few samples."""

    name: str
    corr: float
    bins: list[StateBin]
    top_bin: int
    compression_excess: float | None = None
    extension_excess: float | None = None
    compression_corr: float | None = None
    extension_corr: float | None = None

    @property
    def top(self) -> StateBin:
        return self.bins[self.top_bin]


@dataclass
class ChannelFinding:
    """All numbers :func:`locate` computes for one :class:`ChannelResidual`."""

    test: str
    kind: str
    condition: int | None
    damper: int | None
    channel: str
    n: int
    sample_rate_hz: float
    rrms: float
    residual_rms: float
    residual_mean: float
    noise_rms: float
    excess: float
    significant: bool
    phases: list[PhaseStat]
    dominant_phase: str | None
    spectrum: SpectrumStat
    states: list[StateStat]

    @property
    def label(self) -> str:
        return _label(self.test, self.channel, self.damper)

    @property
    def family(self) -> str:
        return _FAMILY.get(self.channel, self.channel)

    @property
    def mismatch_rms(self) -> float:
        """Residual rms in excess of the noise, ``sqrt(max(rms^2 - sigma^2, 0))`` (units of the channel)."""
        return math.sqrt(max(self.residual_rms**2 - self.noise_rms**2, 0.0))

    def phase(self, name: str) -> PhaseStat | None:
        for p in self.phases:
            if p.name == name:
                return p
        return None

    def state(self, name: str) -> StateStat | None:
        for s in self.states:
            if s.name == name:
                return s
        return None


def _sort_key(c: ChannelFinding) -> tuple:
    return (
        _KIND_ORDER.index(c.kind) if c.kind in _KIND_ORDER else len(_KIND_ORDER),
        c.test,
        _CHANNEL_ORDER.index(c.channel) if c.channel in _CHANNEL_ORDER else len(_CHANNEL_ORDER),
        -1 if c.damper is None else c.damper,
    )


def _phase_masks(t: np.ndarray, phases: Sequence[Phase]) -> list[np.ndarray]:
    masks = []
    for k, p in enumerate(phases):
        if k == len(phases) - 1:
            masks.append((t >= p.t0_s) & (t <= p.t1_s))
        else:
            masks.append((t >= p.t0_s) & (t < p.t1_s))
    return masks


def _phase_stats(t: np.ndarray, r: np.ndarray, sigma: float, phases: Sequence[Phase]) -> list[PhaseStat]:
    total = float(np.dot(r, r))
    out = []
    excess_e = []
    for p, m in zip(phases, _phase_masks(t, phases)):
        nk = int(np.count_nonzero(m))
        e = float(np.dot(r[m], r[m]))
        excess_e.append(max(e - nk * sigma * sigma, 0.0))
        rms = math.sqrt(e / nk) if nk else 0.0
        out.append(
            PhaseStat(
                name=p.name,
                t0_s=float(p.t0_s),
                t1_s=float(p.t1_s),
                n=nk,
                energy_fraction=e / total if total > 0 else 0.0,
                excess_energy_fraction=0.0,
                excess=(rms / sigma if sigma > 0 else (math.inf if rms > 0 else 0.0)) if nk else 0.0,
            )
        )
    tot_x = sum(excess_e)
    for ps, ex in zip(out, excess_e):
        ps.excess_energy_fraction = ex / tot_x if tot_x > 0 else 0.0
    return out


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    if a.size < 3:
        return 0.0
    a = a - a.mean()
    b = b - b.mean()
    den = math.sqrt(float(np.dot(a, a)) * float(np.dot(b, b)))
    return float(np.dot(a, b)) / den if den > 0 else 0.0


def _state_stat(name: str, s: np.ndarray, r: np.ndarray, sigma: float, nbins: int) -> StateStat | None:
    ok = np.isfinite(s)
    s, r = s[ok], r[ok]
    if s.size < nbins:
        return None
    order = np.argsort(s, kind="stable")
    bins = []
    for g in np.array_split(order, nbins):
        rms = math.sqrt(float(np.mean(r[g] ** 2)))
        bins.append(
            StateBin(
                lo=float(s[g].min()),
                hi=float(s[g].max()),
                n=int(g.size),
                rms=rms,
                mean=float(np.mean(r[g])),
                excess=rms / sigma if sigma > 0 else (math.inf if rms > 0 else 0.0),
            )
        )
    top = int(np.argmax([b.rms for b in bins]))
    st = StateStat(name=name, corr=_corr(r, s), bins=bins, top_bin=top)
    if "velocity" in name:
        for sign, attr in ((1.0, "compression"), (-1.0, "extension")):
            m = sign * s > 0
            if np.count_nonzero(m) >= 3:
                rms = math.sqrt(float(np.mean(r[m] ** 2)))
                setattr(st, f"{attr}_excess", rms / sigma if sigma > 0 else math.inf)
                setattr(st, f"{attr}_corr", _corr(r[m], s[m]))
    return st
