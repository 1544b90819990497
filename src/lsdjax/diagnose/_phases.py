"""The phases of a recorded test, found in the measured data (numpy only).

:func:`detect_phases` splits a drop into free fall, impact, compression, rebound and settling
(:data:`PHASE_NAMES`) from the stroke and, optionally, the main-strut force;
:func:`detect_quasi_static_phases` splits a quasi-static cycle into loading and unloading.
:func:`._locate.locate` reports the residual per phase of these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._noise import _moving_average, noise_rms

__all__ = ["PHASE_NAMES", "Phase", "detect_phases", "detect_quasi_static_phases"]

#: Phase names of a drop, in time order, as :func:`detect_phases` returns them.
PHASE_NAMES = ("free_fall", "impact", "compression", "rebound", "settling")


@dataclass(frozen=True)
class Phase:
    """One phase of a test: ``name`` over ``t0_s <= t < t1_s`` (the last phase includes ``t1_s``)."""

    name: str
    t0_s: float
    t1_s: float

    @property
    def duration_s(self) -> float:
        return self.t1_s - self.t0_s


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
