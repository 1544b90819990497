"""Locate a model/recording mismatch and describe it in numbers (numpy + matplotlib only).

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
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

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

#: Phase names of a drop, in time order, as :func:`detect_phases` returns them.
PHASE_NAMES = ("free_fall", "impact", "compression", "rebound", "settling")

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

#: Amplitude ratio over the noise floor that defines the reported spectral band.
BAND_FACTOR = 3.0


# --------------------------------------------------------------------------
# noise floor
# --------------------------------------------------------------------------


def noise_rms(x: Any, order: int = 2) -> float:
    """White-noise rms of a sampled signal, estimated from the data alone.

    Estimator: the ``order``-th difference ``d = diff(x, order)`` removes a
    smooth signal (a polynomial of degree < ``order`` exactly, a smooth
    signal sampled well above its bandwidth nearly so) and turns white noise
    of rms ``sigma`` into a Gaussian of variance ``C(2 order, order) sigma^2``
    (6 sigma^2 for the second difference).  Its spread is taken with the
    median absolute deviation, which ignores the few differences that a sharp
    signal feature dominates::

        sigma = 1.4826 * median(|d - median(d)|) / sqrt(C(2 order, order))

    Exactness and bias: for white Gaussian noise on a smooth signal the
    estimate is consistent (its relative scatter is about ``1.9 / sqrt(n)``
    for ``order = 2``, i.e. 2 % for 10 000 samples; the differences are
    correlated, which makes it larger than the 1.1/sqrt(n) of independent
    samples).  Sharp transients (a touchdown spike, a kink, a step) dominate
    ``order + 1`` differences each; while such samples are a fraction ``p``
    well below one half, the MAD moves up by about ``1.2 p`` relative, so
    1 % of transient-dominated samples biases the estimate up by ~1 %.  A
    smooth signal whose ``order``-th difference is *not* small against the
    noise (an oscillation at frequency ``f`` of amplitude ``A`` adds
    ``A (2 pi f / fs)^order``) inflates the estimate; use a higher ``order``
    then.  Coloured (low-pass filtered) noise is underestimated: the
    estimator sees the noise near the Nyquist frequency only.

    If the MAD is zero (a quantised or noise-free signal) the rms of ``d``
    divided by ``sqrt(C(2 order, order))`` is returned instead (0 for a
    polynomial signal).

    Raises ``ValueError`` for fewer than ``order + 2`` samples or non-finite
    values.
    """
    arr = np.asarray(x, dtype=np.float64).ravel()
    order = int(order)
    if order < 1:
        raise ValueError("noise_rms: order must be >= 1")
    if arr.size < order + 2:
        raise ValueError(f"noise_rms: need at least {order + 2} samples, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("noise_rms: the signal holds NaN or infinity")
    d = np.diff(arr, n=order)
    scale = math.sqrt(math.comb(2 * order, order))
    mad = float(np.median(np.abs(d - np.median(d))))
    if mad > 0.0:
        return 1.482602218505602 * mad / scale
    return float(np.sqrt(np.mean(d * d))) / scale


# --------------------------------------------------------------------------
# phases
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Phase:
    """One phase of a test: ``name`` over ``t0_s <= t < t1_s`` (the last phase includes ``t1_s``)."""

    name: str
    t0_s: float
    t1_s: float

    @property
    def duration_s(self) -> float:
        return self.t1_s - self.t0_s


def _moving_average(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average of odd ``width``; the window shrinks at the ends (no phase shift)."""
    width = max(1, int(width) | 1)
    if width == 1 or x.size < 3:
        return x.copy()
    width = min(width, x.size if x.size % 2 else x.size - 1)
    c = np.concatenate(([0.0], np.cumsum(x)))
    h = width // 2
    i = np.arange(x.size)
    k = np.minimum(np.minimum(i, x.size - 1 - i), h)  # shrink symmetrically at the ends
    lo, hi = i - k, i + k + 1
    return (c[hi] - c[lo]) / (hi - lo)


def _as_mean_signal(x: Any, n: int, what: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 2:  # legs x samples (or samples x legs)
        arr = arr.mean(axis=0) if arr.shape[1] == n else arr.mean(axis=1)
    arr = arr.ravel()
    if arr.size != n:
        raise ValueError(f"detect_phases: {what} has {arr.size} samples, time_s has {n}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"detect_phases: {what} holds NaN or infinity")
    return arr


def _vertex(t: np.ndarray, x: np.ndarray, i0: int, keep: np.ndarray) -> float:
    """Time of the maximum of ``x`` near sample ``i0``.

    Over the contiguous run of ``keep`` around ``i0``, ``x`` is fitted (least squares) by two
    half-parabolas that meet with zero slope at the vertex ``tv``, each side with its own
    curvature: ``p - cL (t - tv)^2`` before and ``p - cR (t - tv)^2`` after.  A stroke
    maximum has zero velocity but, in general, different accelerations on its two sides,
    where a single parabola's (or cubic's) vertex leans toward the flatter side.  ``tv`` is
    searched over the samples of the run, then refined by a parabola through the three best
    residual sums.  ``t[i0]`` when the run is too short.
    """
    lo = i0
    while lo > 0 and keep[lo - 1]:
        lo -= 1
    hi = i0
    while hi < x.size - 1 and keep[hi + 1]:
        hi += 1
    if hi - lo < 8:
        return float(t[i0])
    tt = t[lo : hi + 1]
    xx = x[lo : hi + 1]
    scale = float(tt[-1] - tt[0])
    m = tt.size
    cand = range(2, m - 2)
    sse = np.full(m, np.inf)
    ones = np.ones(m)
    for j in cand:
        u = ((tt - tt[j]) / scale) ** 2
        left = np.where(np.arange(m) < j, u, 0.0)
        right = np.where(np.arange(m) >= j, u, 0.0)
        A = np.column_stack((ones, left, right))
        coef, res, *_ = np.linalg.lstsq(A, xx, rcond=None)
        if coef[1] > 0 or coef[2] > 0:  # not a maximum
            continue
        r = xx - A @ coef
        sse[j] = float(r @ r)
    j = int(np.argmin(sse))
    if not np.isfinite(sse[j]):
        return float(t[i0])
    tv = float(tt[j])
    if 0 < j < m - 1 and np.isfinite(sse[j - 1]) and np.isfinite(sse[j + 1]):
        den = sse[j - 1] - 2.0 * sse[j] + sse[j + 1]
        if den > 0:
            tv += 0.5 * (sse[j - 1] - sse[j + 1]) / den * float(tt[j + 1] - tt[j])
    return tv


def detect_phases(
    time_s: Any,
    stroke_m: Any,
    force_N: Any = None,
    *,
    impact_s: float = 0.030,
    smooth_s: float = 0.002,
) -> list[Phase]:
    """The phases of one drop, found in the measured data.

    ``stroke_m`` is the stroke (mean over legs; a 2-D legs x samples array is
    averaged), compression positive; ``force_N`` optionally the main-strut
    force (mean over legs), any sign convention.  Returns the five phases of
    :data:`PHASE_NAMES`, contiguous, covering ``[time_s[0], time_s[-1]]``; a
    phase the record does not reach (e.g. settling when the rebound minimum
    is the last sample) has zero length.

    * ``free_fall``: until touchdown.  The stroke is smoothed with a centred
      moving average of ``smooth_s``; the free-fall baseline is the median
      of the smoothed stroke over the first quarter of the time before it
      reaches half its peak; touchdown is where the stroke first exceeds
      ``baseline + max(8 sigma_s, 1 % of the peak)`` (``sigma_s`` the noise
      of the smoothed stroke, from :func:`noise_rms`), refined by fitting a
      line to the raw stroke between that threshold and three times it and
      intersecting it with the baseline (the leading edge is near-linear).
    * ``impact``: touchdown to the end of the touchdown force transient.
      With ``force_N``: the first peak of ``|force - free-fall force|``
      (the "force valley" of a compression-negative force) that is followed
      by a recovery of at least ``max(5 sigma, 10 % of the peak)``, and the
      end is the bottom of that recovery (where the force turns back to the
      compression trend); bounded to ``[touchdown + 2 ms, touchdown +
      impact_s]``.  Without a force, or when no such valley is found,
      ``touchdown + impact_s``.  Never past the maximum stroke.
    * ``compression``: to the maximum stroke (argmax of the stroke smoothed
      over 10 ms, refined by a quadratic fit to the raw stroke where it is
      within ``max(10 sigma, 3 % of the peak)`` of the maximum).
    * ``rebound``: maximum stroke to the next stroke minimum, a minimum
      followed by a rise of at least ``max(6 sigma_s, 2 % of the peak)``
      (refined like the maximum).  If the stroke only decays, the rebound
      ends where the stroke first comes within ``max(5 sigma, 5 % of the
      stroke lost since the maximum)`` of its final level (median of the last 5 %).
    * ``settling``: the rest of the record.

    Raises ``ValueError`` when the stroke never leaves its free-fall
    baseline (no touchdown) or the arrays are malformed.
    """
    t = np.asarray(time_s, dtype=np.float64).ravel()
    n = t.size
    if n < 20:
        raise ValueError(f"detect_phases: need at least 20 samples, got {n}")
    if not np.all(np.diff(t) > 0):
        raise ValueError("detect_phases: time_s must be strictly increasing")
    s = _as_mean_signal(stroke_m, n, "stroke_m")
    dt = float(np.median(np.diff(t)))

    w = max(3, int(round(smooth_s / dt)) | 1)
    ss = _moving_average(s, w)
    sigma = noise_rms(s)
    sigma_s = sigma / math.sqrt(w)

    # baseline from the early record, before the stroke reaches half its peak
    i_half = int(np.argmax(ss >= 0.5 * (ss.max() + ss[: max(5, n // 50)].mean())))
    n_base = max(5, i_half // 4)
    baseline = float(np.median(ss[:n_base]))
    amp = float(ss.max() - baseline)
    thr = max(8.0 * sigma_s, 0.01 * amp)
    if amp <= thr or not np.any(ss[n_base:] > baseline + thr):
        raise ValueError("detect_phases: the stroke never leaves its free-fall baseline: no touchdown found")
    i_thr = n_base + int(np.argmax(ss[n_base:] > baseline + thr))
    above3 = ss[i_thr:] > baseline + 3.0 * thr
    i_thr3 = i_thr + (int(np.argmax(above3)) if np.any(above3) else 0)
    i_thr3 = max(i_thr3, i_thr + 4)
    i_thr3 = min(i_thr3, n - 1)
    t_td = float(t[i_thr])
    if i_thr3 - i_thr >= 2:
        b, a = np.polyfit(t[i_thr : i_thr3 + 1], s[i_thr : i_thr3 + 1], 1)
        if b > 0:
            t_line = (baseline - a) / b
            # accept the extrapolation if it lands within the smoothing window plus the ramp
            if t[0] <= t_line <= t_td and t_td - t_line <= (i_thr3 - i_thr + w) * dt:
                t_td = float(t_line)
    i_td = int(np.searchsorted(t, t_td))

    # maximum stroke
    w10 = max(3, int(round(0.010 / dt)) | 1)
    ss10 = _moving_average(s, w10)
    i_max = i_td + int(np.argmax(ss10[i_td:]))
    peak = float(ss10[i_max])
    keep = ss10 >= peak - max(6.0 * sigma, 0.02 * (peak - baseline))
    t_max = _vertex(t, s, i_max, keep)
    t_max = max(t_max, t_td)
    i_max = min(int(np.searchsorted(t, t_max)), n - 1)

    # impact: end of the touchdown force transient
    t_imp = t_td + impact_s
    if force_N is not None:
        f = _as_mean_signal(force_N, n, "force_N")
        wf = max(3, int(round(0.001 / dt)) | 1)
        fs_ = _moving_average(f, wf)
        f0 = float(np.median(fs_[: max(5, i_td // 2)])) if i_td > 5 else float(fs_[0])
        g = np.abs(fs_ - f0)
        sig_f = noise_rms(f) / math.sqrt(wf)
        i_end = min(n - 1, int(np.searchsorted(t, t_td + impact_s)))
        run_max, i_pk, found = -1.0, -1, None
        for i in range(i_td, i_end + 1):
            if g[i] > run_max:
                run_max, i_pk = g[i], i
            elif g[i] < run_max - max(5.0 * sig_f, 0.1 * run_max):
                # a valley (peak of |force|) followed by a recovery: find its bottom
                run_min, i_mn = g[i], i
                for j in range(i, i_end + 1):
                    if g[j] < run_min:
                        run_min, i_mn = g[j], j
                    elif g[j] > run_min + max(5.0 * sig_f, 0.05 * run_max):
                        break
                found = i_mn
                break
        if found is not None:
            t_imp = float(t[found])
        t_imp = min(max(t_imp, t_td + 0.002), t_td + impact_s)
    t_imp = min(t_imp, t_max)

    # rebound: next stroke minimum after the maximum
    t_end = float(t[-1])
    rise = max(6.0 * sigma / math.sqrt(w10), 0.02 * (peak - baseline))
    i_min = None
    run_min, i_mn = math.inf, i_max
    for i in range(i_max, n):
        if ss10[i] < run_min:
            run_min, i_mn = ss10[i], i
        elif ss10[i] > run_min + rise:
            i_min = i_mn
            break
    if i_min is not None:
        keep = ss10 <= ss10[i_min] + max(6.0 * sigma, 0.02 * (peak - ss10[i_min]))
        t_reb = _vertex(t, -s, i_min, keep)
    else:
        final = float(np.median(s[-max(5, n // 20) :]))
        tol = max(5.0 * sigma, 0.05 * max(peak - final, 0.0))
        close = np.abs(ss10[i_max:] - final) <= tol
        t_reb = float(t[i_max + int(np.argmax(close))]) if np.any(close) else t_end
    t_reb = min(max(t_reb, t_max), t_end)

    edges = [float(t[0]), t_td, t_imp, t_max, t_reb, t_end]
    for k in range(1, len(edges)):
        edges[k] = min(max(edges[k], edges[k - 1]), t_end)
    return [Phase(name, edges[k], edges[k + 1]) for k, name in enumerate(PHASE_NAMES)]


def detect_quasi_static_phases(time_s: Any, stroke_m: Any) -> list[Phase]:
    """``loading`` (to the maximum stroke of the smoothed stroke) and ``unloading`` (the rest) of a quasi-static cycle."""
    t = np.asarray(time_s, dtype=np.float64).ravel()
    s = np.asarray(stroke_m, dtype=np.float64).ravel()
    if t.size != s.size or t.size < 3:
        raise ValueError("detect_quasi_static_phases: time_s and stroke_m must have one length >= 3")
    i = int(np.argmax(_moving_average(s, 5)))
    return [Phase("loading", float(t[0]), float(t[i])), Phase("unloading", float(t[i]), float(t[-1]))]


# --------------------------------------------------------------------------
# inputs and results
# --------------------------------------------------------------------------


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
    may be empty.  The residual is ``measured - model``.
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
class SpectrumStat:
    """Residual spectrum against the noise floor and the measured signal.

    ``peak_hz``: centre of the residual's spectral peak: the maximum of the band-smoothed
    PSD, refined on the 16x zero-padded periodogram by a least-squares parabola over the
    peak's half-maximum width ``peak_width_hz`` (a broad peak is a short transient or a
    drift; for a short burst the centre sits slightly below its carrier: a 25 Hz
    sinusoid decaying with tau = 50 ms reads ~24.5 Hz); ``peak_ratio``: residual ASD / noise-floor ASD there (smoothed);
    ``peak_vs_measured``: residual ASD / measured-signal ASD there; ``significant``: peak_ratio >
    :data:`BAND_FACTOR`; ``band_lo_hz``/``band_hi_hz``: the contiguous band around the peak
    where the smoothed residual ASD exceeds ``BAND_FACTOR`` times the noise floor (None if not
    significant); ``above_floor_hz``: total bandwidth above that level; ``resolution_hz``: the
    raw frequency resolution ``fs / n``; ``smoothing_hz``: width of the band smoothing."""

    peak_hz: float
    peak_width_hz: float
    peak_ratio: float
    peak_vs_measured: float
    significant: bool
    band_lo_hz: float | None
    band_hi_hz: float | None
    above_floor_hz: float
    resolution_hz: float
    smoothing_hz: float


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


# --------------------------------------------------------------------------
# spectra
# --------------------------------------------------------------------------


def _tukey(n: int, alpha: float = 0.2) -> np.ndarray:
    w = np.ones(n)
    if alpha <= 0 or n < 3:
        return w
    width = alpha * (n - 1) / 2.0
    i = np.arange(n, dtype=np.float64)
    left = i < width
    w[left] = 0.5 * (1.0 - np.cos(np.pi * i[left] / width))
    right = i > (n - 1) - width
    w[right] = 0.5 * (1.0 - np.cos(np.pi * ((n - 1) - i[right]) / width))
    return w


def _periodogram(x: np.ndarray, fs: float, nfft: int) -> tuple[np.ndarray, np.ndarray]:
    """One-sided PSD with a Tukey(0.2) window, normalised so white noise of rms s gives 2 s^2 / fs."""
    w = _tukey(x.size)
    X = np.fft.rfft(w * x, nfft)
    p = (np.abs(X) ** 2) / (fs * float(np.sum(w * w)))
    p[1:] *= 2.0
    if nfft % 2 == 0:
        p[-1] /= 2.0
    return np.fft.rfftfreq(nfft, 1.0 / fs), p


def _smooth_bins(p: np.ndarray, k: int) -> np.ndarray:
    return _moving_average(p, k)


def residual_spectrum(
    x: Any, sample_rate_hz: float, smooth_bins: int = 9
) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies and band-smoothed one-sided PSD of ``x`` (Tukey(0.2)-windowed periodogram,
    averaged over ``smooth_bins`` adjacent raw bins; white noise of rms ``s`` has level
    ``2 s^2 / fs``, its smoothed estimate scatters by ~``1/sqrt(smooth_bins)``)."""
    arr = np.asarray(x, dtype=np.float64).ravel()
    f, p = _periodogram(arr, float(sample_rate_hz), arr.size)
    return f, _smooth_bins(p, smooth_bins)


def _spectrum_stat(r: np.ndarray, m: np.ndarray, fs: float, sigma: float, smooth_bins: int) -> SpectrumStat:
    n = r.size
    f, pr = residual_spectrum(r, fs, smooth_bins)
    _, pm = residual_spectrum(m, fs, smooth_bins)
    floor = 2.0 * sigma * sigma / fs
    k = int(np.argmax(pr))
    # refine on the zero-padded periodogram: within the smoothing width of the smoothed peak, the
    # centre of the peak = vertex of a least-squares parabola over its half-maximum width (the
    # periodogram lightly smoothed over one raw bin to find that width).  A parabola over the
    # whole peak averages the signal x noise cross-term that makes a raw argmax scatter.
    nfft = int(min(1 << 21, 1 << int(math.ceil(math.log2(max(16 * n, 2))))))
    fz, pz = _periodogram(r, fs, nfft)
    df = fs / n
    dz = fz[1] - fz[0]
    pzs = _moving_average(pz, max(1, int(round(df / dz))) | 1)
    kz = int(np.argmin(np.abs(fz - f[k])))
    half = max(1, int(round(0.5 * smooth_bins * df / dz)))
    lo_z, hi_z = max(0, kz - half), min(fz.size - 1, kz + half)
    kk = lo_z + int(np.argmax(pzs[lo_z : hi_z + 1]))
    a, b = kk, kk
    while a > 0 and pzs[a - 1] > 0.5 * pzs[kk]:
        a -= 1
    while b < fz.size - 1 and pzs[b + 1] > 0.5 * pzs[kk]:
        b += 1
    peak_hz = float(fz[kk])
    if b - a >= 4:
        c2, c1, _ = np.polyfit(fz[a : b + 1] - fz[kk], pz[a : b + 1], 2)
        if c2 < 0:
            v = float(fz[kk] - c1 / (2.0 * c2))
            if fz[a] <= v <= fz[b]:
                peak_hz = v
    width_hz = float(fz[b] - fz[a] + dz)
    ratio = math.sqrt(pr[k] / floor) if floor > 0 else math.inf
    vs_meas = math.sqrt(pr[k] / pm[k]) if pm[k] > 0 else math.inf
    above = pr > (BAND_FACTOR**2) * floor
    significant = bool(ratio > BAND_FACTOR)
    lo = hi = None
    if significant:
        a = b = k
        while a > 0 and above[a - 1]:
            a -= 1
        while b < f.size - 1 and above[b + 1]:
            b += 1
        lo, hi = float(f[a]), float(f[b])
    return SpectrumStat(
        peak_hz=peak_hz,
        peak_width_hz=width_hz,
        peak_ratio=float(ratio),
        peak_vs_measured=float(vs_meas),
        significant=significant,
        band_lo_hz=lo,
        band_hi_hz=hi,
        above_floor_hz=float(np.count_nonzero(above) * df),
        resolution_hz=float(df),
        smoothing_hz=float(smooth_bins * df),
    )


# --------------------------------------------------------------------------
# per-channel numbers
# --------------------------------------------------------------------------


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


def _channel_finding(
    res: ChannelResidual, phases: Sequence[Phase] | None, threshold: float, nbins: int, smooth_bins: int
) -> ChannelFinding:
    t, m = res.time_s, res.measured
    r = res.residual
    n = r.size
    fs = 1.0 / float(np.median(np.diff(t)))
    sigma = noise_rms(m)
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
        spectrum=_spectrum_stat(r, m, fs, sigma, smooth_bins),
        states=states,
    )


# --------------------------------------------------------------------------
# sentences
# --------------------------------------------------------------------------


def _unit(name: str) -> tuple[str, float]:
    if name.endswith("_m_s2"):
        return "m/s^2", 1.0
    if name.endswith("_m_s"):
        return "m/s", 1.0
    if name.endswith("_N"):
        return "kN", 1e-3
    if name.endswith("_m"):
        return "mm", 1e3
    if name.endswith("_Pa"):
        return "MPa", 1e-6
    return "", 1.0


def _fmt_range(name: str, lo: float, hi: float) -> str:
    u, k = _unit(name)
    return f"{lo * k:.3g} to {hi * k:.3g}{(' ' + u) if u else ''}"


def _top_state(c: ChannelFinding) -> StateStat | None:
    return max(c.states, key=lambda s: s.top.rms) if c.states else None


def _corr_state(c: ChannelFinding) -> StateStat | None:
    return max(c.states, key=lambda s: abs(s.corr)) if c.states else None


def _x(v: float) -> str:
    return "inf" if math.isinf(v) else f"{v:.1f}"


def _channel_sentence(c: ChannelFinding) -> str:
    parts = [f"{c.label}: residual {_x(c.excess)}x the noise floor (rrms {100 * c.rrms:.1f}%, noise rms {c.noise_rms:.3g})"]
    if c.dominant_phase is not None:
        p = c.phase(c.dominant_phase)
        parts.append(
            f"{100 * p.excess_energy_fraction:.0f}% of it in the {p.name} phase "
            f"({p.t0_s:.3f}-{p.t1_s:.3f} s, {_x(p.excess)}x the noise floor there)"
        )
    sp = c.spectrum
    if sp.significant:
        parts.append(
            f"spectral peak at {sp.peak_hz:.1f} Hz (half-power width {sp.peak_width_hz:.1f} Hz, "
            f"{_x(sp.peak_ratio)}x the noise floor, "
            f"{sp.peak_vs_measured:.2g}x the measured signal there; above {BAND_FACTOR:.0f}x the noise floor "
            f"over {sp.band_lo_hz:.1f}-{sp.band_hi_hz:.1f} Hz)"
        )
    else:
        parts.append(f"no spectral peak above {BAND_FACTOR:.0f}x the noise floor (broadband)")
    top = _top_state(c)
    if top is not None:
        parts.append(
            f"largest where {top.name} is {_fmt_range(top.name, top.top.lo, top.top.hi)} "
            f"({_x(top.top.excess)}x the noise floor, mean {top.top.mean:+.3g})"
        )
        cs = _corr_state(c)
        parts.append(f"correlation with {cs.name} {cs.corr:+.2f}")
        for st in c.states:
            if st.compression_excess is not None and st.extension_excess is not None:
                parts.append(
                    f"{st.name}: {_x(st.compression_excess)}x the noise floor in compression "
                    f"(corr {st.compression_corr:+.2f}) vs {_x(st.extension_excess)}x in extension "
                    f"(corr {st.extension_corr:+.2f})"
                )
    return ", ".join(parts)


def _join(items: Sequence[str]) -> str:
    items = list(items)
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def _family_label(fams: Sequence[str], present: Sequence[str]) -> str:
    fs = set(fams)
    if not fs:
        return "none"
    if len(fs) == len(set(present)) and len(fs) > 1:
        return "all drop channels"
    if fs == {"stroke", "main force"}:
        return "stroke and force together"
    if fs == {"main force", "aux force"}:
        return "main and aux force together"
    if len(fs) == 1:
        return f"{fams[0]} only"
    return _join([f for f in _FAMILY_ORDER if f in fs] + sorted(fs - set(_FAMILY_ORDER))) + " together"


def _fam_sorted(fams: set[str]) -> list[str]:
    return [f for f in _FAMILY_ORDER if f in fams] + sorted(fams - set(_FAMILY_ORDER))


def _patterns(chs: Sequence[ChannelFinding]) -> tuple[dict[str, str], list[str], dict[str, str]]:
    """Pattern labels, pattern sentences and clause pieces for the headline."""
    pat: dict[str, str] = {}
    sentences: list[str] = []
    drops = [c for c in chs if c.kind == "drop"]
    qs = [c for c in chs if c.kind == "quasi_static"]
    sig_d = [c for c in drops if c.significant]
    sig_q = [c for c in qs if c.significant]
    sig = [c for c in chs if c.significant]
    if not sig:
        return pat, sentences, {}
    lead = max(sig, key=lambda c: c.excess)
    pat["leading"] = lead.family

    if drops:
        present = _fam_sorted({c.family for c in drops})
        fams = _fam_sorted({c.family for c in sig_d})
        pat["drop_channels"] = _family_label(fams, present)
        tests = sorted({c.test for c in drops})
        stests = sorted({c.test for c in sig_d})
        if not stests:
            pat["drop_tests"] = "none"
        elif stests == tests:
            pat["drop_tests"] = f"all drops ({', '.join(tests)})" if len(tests) > 1 else f"the drop ({tests[0]})"
        else:
            pat["drop_tests"] = f"{', '.join(stests)} only (of {len(tests)} drops)"
        # per-leg consistency, over leg channels of the drops
        legs_all = sorted({c.damper for c in drops if c.damper is not None})
        legs_sig = sorted({c.damper for c in sig_d if c.damper is not None})
        if legs_all and len(legs_all) > 1:
            if not legs_sig:
                pat["legs"] = "none (no leg channel significant)"
            elif legs_sig == legs_all:
                # all legs; also say whether the legs agree in size
                per_leg = {}
                for d in legs_all:
                    xs = [c.excess for c in sig_d if c.damper == d]
                    per_leg[d] = max(xs)
                lo, hi = min(per_leg.values()), max(per_leg.values())
                pat["legs"] = "all legs"
                pat["legs_spread"] = f"largest leg excess {lo:.1f}x to {hi:.1f}x"
            elif len(legs_sig) == 1:
                pat["legs"] = f"one leg only (damper {legs_sig[0]})"
            else:
                pat["legs"] = f"legs {', '.join(map(str, legs_sig))} of {len(legs_all)}"
        # amplitude dependence: mismatch rms per condition on matched channels
        conds = sorted({c.condition for c in drops if c.condition is not None})
        if len(conds) >= 2:
            keys = {(c.channel, c.damper) for c in sig_d}
            by = {(c.condition, c.channel, c.damper): c for c in drops}
            lo_c = conds[0]
            texts, worse = [], []
            for hc in conds[1:]:
                ratios, rr_lo, rr_hi = [], [], []
                for ch, dm in keys:
                    a, b = by.get((lo_c, ch, dm)), by.get((hc, ch, dm))
                    if a is None or b is None:
                        continue
                    if a.mismatch_rms > 0:
                        ratios.append(b.mismatch_rms / a.mismatch_rms)
                    elif b.mismatch_rms > 0:
                        ratios.append(math.inf)
                    rr_lo.append(a.rrms)
                    rr_hi.append(b.rrms)
                if not ratios:
                    continue
                q = float(np.median(ratios))
                txt = (
                    f"mismatch rms in condition {hc} {_x(q)}x that of condition {lo_c} "
                    f"(median over {len(ratios)} channels; rrms {100 * np.median(rr_hi):.1f}% vs "
                    f"{100 * np.median(rr_lo):.1f}%)"
                )
                texts.append(txt)
                if q > 1.25:
                    worse.append(f"condition {hc} worse than condition {lo_c}")
                elif q < 0.8:
                    worse.append(f"condition {lo_c} worse than condition {hc}")
                else:
                    worse.append(f"similar in conditions {lo_c} and {hc}")
            if worse:
                pat["conditions"] = "; ".join(worse)
                pat["conditions_detail"] = "; ".join(texts)
    if qs:
        if sig_q:
            d_all = sorted({c.damper for c in qs if c.damper is not None})
            d_sig = sorted({c.damper for c in sig_q if c.damper is not None})
            pat["quasi_static"] = (
                f"dampers {', '.join(map(str, d_sig))} of {len(d_all)}" if d_sig != d_all else "all dampers"
            )
        else:
            pat["quasi_static"] = "none"
    if drops and qs:
        if sig_d and sig_q:
            pat["scope"] = "quasi-static too"
        elif sig_d:
            pat["scope"] = "drops only"
        else:
            pat["scope"] = "quasi-static only"
    elif drops:
        pat["scope"] = "drops (no quasi-static residuals given)"
    else:
        pat["scope"] = "quasi-static (no drop residuals given)"

    # sentences
    if drops and sig_d:
        s = f"Pattern in the drops: significant excess in {pat['drop_channels']}, in {pat['drop_tests']}"
        if "legs" in pat:
            s += f"; legs: {pat['legs']}"
            if "legs_spread" in pat:
                s += f" ({pat['legs_spread']})"
        if "conditions" in pat:
            s += f"; {pat['conditions']}: {pat['conditions_detail']}"
        s += "."
        sentences.append(s)
    if qs:
        if sig_q:
            top_q = max(sig_q, key=lambda c: c.excess)
            sentences.append(
                f"Quasi-static tests: significant excess in {pat['quasi_static']} "
                f"(largest {top_q.test}, {_x(top_q.excess)}x the noise floor); scope: {pat['scope']}."
            )
        else:
            mx = max(c.excess for c in qs)
            sentences.append(
                f"Quasi-static tests: all within {mx:.1f}x the noise floor; scope: {pat['scope']}."
            )
    # headline clause
    clause: dict[str, str] = {}
    same = [c for c in chs if c.channel == lead.channel and c.damper == lead.damper and c.kind == lead.kind]
    same_sig = sorted({c.test for c in same if c.significant})
    all_tests = sorted({c.test for c in same})
    kind_word = "drops" if lead.kind == "drop" else "quasi-static tests"
    if len(all_tests) > 1:
        clause["where"] = (
            f"found in all {kind_word}" if same_sig == all_tests else f"found in {', '.join(same_sig)} only"
        )
    if lead.kind == "drop" and qs:
        clause["other"] = "also in the quasi-static tests" if sig_q else "not in the quasi-static tests"
    if lead.kind == "quasi_static" and drops:
        clause["other"] = "also in the drops" if sig_d else "not in the drops"
    scope = {"drops only": "drops-only", "quasi-static only": "quasi-static-only"}.get(pat["scope"], pat["scope"])
    if pat["scope"].startswith("drops ("):
        scope = "drop"
    elif pat["scope"].startswith("quasi-static ("):
        scope = "quasi-static"
    what = f"a {scope}, {lead.family}-led mismatch"
    extra = []
    if lead.kind == "drop" and "drop_channels" in pat:
        extra.append(pat["drop_channels"])
    if lead.kind == "drop" and pat.get("legs", "").startswith("one leg"):
        extra.append(pat["legs"])
    if extra:
        what += f" ({'; '.join(extra)})"
    clause["what"] = what
    return pat, sentences, clause


# --------------------------------------------------------------------------
# locate
# --------------------------------------------------------------------------


def _sort_key(c: ChannelFinding) -> tuple:
    return (
        _KIND_ORDER.index(c.kind) if c.kind in _KIND_ORDER else len(_KIND_ORDER),
        c.test,
        _CHANNEL_ORDER.index(c.channel) if c.channel in _CHANNEL_ORDER else len(_CHANNEL_ORDER),
        -1 if c.damper is None else c.damper,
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


# --------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------


def _new_figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), constrained_layout=True)
    FigureCanvasAgg(fig)
    return fig


def mismatch_map_figure(located: Located, path: str | Path) -> Path:
    """Heat map of the mismatch: rows = (test, channel, damper), columns = the whole record and
    each phase, colour = residual rms / noise floor (log scale; 1 = noise), with the values
    written in; a side panel gives each row's spectral peak frequency (filled marker: above 3x
    the noise floor).  Saved as PNG (Agg backend, no global matplotlib state); returns the path."""
    from matplotlib.colors import LogNorm

    rows = sorted(located.channels, key=_sort_key)
    names: list[str] = []
    for c in rows:
        for p in c.phases:
            if p.name not in names:
                names.append(p.name)
    canon = [n for n in PHASE_NAMES if n in names] + [n for n in names if n not in PHASE_NAMES]
    cols = ["whole"] + canon
    z = np.full((len(rows), len(cols)), np.nan)
    for i, c in enumerate(rows):
        z[i, 0] = c.excess
        for p in c.phases:
            if p.n > 0:
                z[i, cols.index(p.name)] = p.excess
    finite = z[np.isfinite(z) & (z > 0)]
    vmax = max(3.0, float(finite.max()) if finite.size else 3.0)
    h = max(3.0, 0.28 * len(rows) + 1.6)
    fig = _new_figure(11.0, h)
    gs = fig.add_gridspec(1, 2, width_ratios=[3.2, 1.0])
    ax = fig.add_subplot(gs[0, 0])
    zz = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    import matplotlib

    cmap = matplotlib.colormaps["magma_r"].with_extremes(under="white", bad="white")
    im = ax.imshow(zz, aspect="auto", cmap=cmap, norm=LogNorm(vmin=1.0, vmax=vmax), interpolation="nearest")
    ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right")
    ax.set_yticks(range(len(rows)), [c.label for c in rows], fontsize=7)
    if len(rows) <= 60:
        for i in range(len(rows)):
            for j in range(len(cols)):
                if np.isfinite(z[i, j]):
                    v = z[i, j]
                    ax.text(j, i, _x(v), ha="center", va="center", fontsize=6,
                            color="white" if v > math.sqrt(vmax) * 1.3 else "black")
    cb = fig.colorbar(im, ax=ax, shrink=0.8, extend="min")
    cb.set_label("residual rms / noise floor (white: below 1)")
    ax.set_title(f"mismatch map (significant: > {located.threshold:g}x)")
    ax2 = fig.add_subplot(gs[0, 1], sharey=ax)
    for i, c in enumerate(rows):
        sp = c.spectrum
        f = max(sp.peak_hz, sp.resolution_hz / 2)
        ax2.plot([f], [i], "o", color="C3" if sp.significant else "0.6",
                 mfc="C3" if sp.significant else "none", ms=5)
        if sp.significant and sp.band_lo_hz is not None:
            ax2.plot([max(sp.band_lo_hz, sp.resolution_hz / 2), max(sp.band_hi_hz, sp.resolution_hz / 2)], [i, i],
                     "-", color="C3", lw=1, alpha=0.6)
    ax2.set_xscale("log")
    ax2.set_xlabel("spectral peak [Hz]")
    ax2.grid(alpha=0.3, which="both")
    ax2.tick_params(labelleft=False)
    ax2.set_title("peak (filled: > 3x floor)", fontsize=9)
    ax.set_ylim(len(rows) - 0.5, -0.5)
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path


def spectra_figure(
    residuals_before: Sequence[ChannelResidual],
    residuals_after: Sequence[ChannelResidual],
    path: str | Path,
    labels: tuple[str, str] = ("before", "after"),
    smooth_bins: int = 9,
) -> Path:
    """Residual amplitude spectral densities before/after (e.g. two models), one panel per
    channel kind (channel name), power-averaged over the channels of that kind, with the
    noise-floor level ``sqrt(2 sigma^2 / fs)`` (sigma: :func:`noise_rms` of the measured
    signals) as a dashed line.  Spectra of channels of one kind are interpolated onto the
    frequency grid of the first one.  Saved as PNG; returns the path."""
    kinds: list[str] = []
    for r in list(residuals_before) + list(residuals_after):
        if r.channel not in kinds:
            kinds.append(r.channel)
    kinds.sort(key=lambda k: _CHANNEL_ORDER.index(k) if k in _CHANNEL_ORDER else len(_CHANNEL_ORDER))
    n = max(1, len(kinds))
    ncol = min(3, n)
    nrow = (n + ncol - 1) // ncol
    fig = _new_figure(4.3 * ncol, 3.2 * nrow)
    axes = [fig.add_subplot(nrow, ncol, i + 1) for i in range(n)]

    def avg(rs: Sequence[ChannelResidual]):
        grid = None
        acc, floors = [], []
        for r in rs:
            fs = 1.0 / float(np.median(np.diff(r.time_s)))
            f, p = residual_spectrum(r.residual, fs, smooth_bins)
            if grid is None:
                grid = f
            acc.append(np.interp(grid, f, p))
            sig = noise_rms(r.measured)
            floors.append(2.0 * sig * sig / fs)
        if grid is None:
            return None
        return grid, np.sqrt(np.mean(acc, axis=0)), math.sqrt(float(np.mean(floors)))

    for ax, k in zip(axes, kinds):
        floor = None
        for rs, lab, col in ((residuals_before, labels[0], "C0"), (residuals_after, labels[1], "C3")):
            out = avg([r for r in rs if r.channel == k])
            if out is None:
                continue
            f, a, fl = out
            m = f > 0
            ax.loglog(f[m], a[m], "-", color=col, lw=1.1, label=f"{lab} ({sum(r.channel == k for r in rs)} ch)")
            floor = fl if floor is None else floor
        if floor is not None:
            ax.axhline(floor, color="0.3", ls="--", lw=1, label="noise floor")
            ax.axhline(BAND_FACTOR * floor, color="0.6", ls=":", lw=1, label=f"{BAND_FACTOR:.0f}x floor")
        u, _ = _unit(k)
        ax.set_title(k)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("residual ASD [unit/sqrt(Hz)]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path
