"""Sensor-noise model of a recorded channel, estimated from its quiet part (numpy only).

A drop's free fall (release to just before touchdown) is the one stretch of a drop record in
which every true signal is known to be smooth: the damper hangs at full extension (stroke and
strut forces constant), the body falls at -g.  What a channel shows there beyond a straight
line is sensor noise: white, coloured (drift, 1/f) or periodic (mains hum).

:func:`estimate_noise` fits an autoregressive model of order ``p`` (chosen by BIC, at most
:data:`MAX_ORDER`) to the pooled autocovariance of such segments (Yule-Walker, Levinson-Durbin):

    x_t = sum_{k=1..p} phi_k x_{t-k} + e_t,   e_t white with rms ``sigma``.

:class:`ChannelNoise` holds it as a whitening filter ``a = (1, -phi_1, ..., -phi_p)``: the
filtered residual ``(a * r) / sigma`` is, under the model, white with unit variance, so a sum of
its squares is a chi-square with one degree of freedom per sample, whatever the colour.  White
noise gives ``p = 0`` and ``sigma`` = the segment's rms.  Assumptions and limits are in
``docs/noise.md``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

import numpy as np

from ._errors import PrepError

__all__ = ["ChannelNoise", "MAX_ORDER", "estimate_noise", "free_fall_end_s", "free_fall_mask", "long_run_covariance", "series_covariance",
           "noise_rms"]

MAX_ORDER = 32  # longest whitening filter; a hum and its harmonics need two poles each
MIN_SAMPLES = 64  # fewer pooled quiet samples than this: the white level only


@dataclasses.dataclass(frozen=True)
class ChannelNoise:
    """Noise model of one channel: ``sigma`` (innovation rms, channel units), ``ar`` the whitening
    filter ``(1, -phi_1, ..., -phi_p)``, ``total_rms`` the rms of the quiet segments after the
    straight line is removed, ``n_quiet`` the number of quiet samples it was estimated from.
    ``source`` says where it came from: ``"free fall"`` or ``"second difference"`` (the white level
    of the whole record, when there is no quiet part long enough)."""

    sigma: float
    ar: tuple
    total_rms: float
    n_quiet: int
    source: str = "free fall"

    @property
    def order(self) -> int:
        return len(self.ar) - 1

    @property
    def colour(self) -> float:
        """``(total_rms / sigma)^2``: 1 for white noise; the factor by which the whole noise variance
        exceeds the part that cannot be predicted from the past samples."""
        return (self.total_rms / self.sigma) ** 2 if self.sigma > 0 else 1.0

    def filter(self, length: int = MAX_ORDER + 1) -> np.ndarray:
        """The whitening filter divided by ``sigma``, zero-padded to ``length`` taps."""
        a = np.zeros(length)
        a[: len(self.ar)] = np.asarray(self.ar) / self.sigma
        return a

    def whiten(self, x) -> np.ndarray:
        """``(a * x) / sigma`` along the last axis, the first samples with the filter truncated."""
        x = np.asarray(x, dtype=np.float64)
        out = np.zeros_like(x)
        n = x.shape[-1]
        for k, ak in enumerate(self.ar):
            if k < n:
                out[..., k:] += ak * x[..., : n - k]
        return out / self.sigma

    def psd(self, freq_hz, sample_rate_hz: float) -> np.ndarray:
        """One-sided power spectral density of the modelled noise, ``2 sigma^2 / (fs |A(f)|^2)``."""
        w = 2.0 * math.pi * np.asarray(freq_hz, dtype=np.float64) / float(sample_rate_hz)
        k = np.arange(len(self.ar))
        A = np.exp(-1j * np.outer(w, k)) @ np.asarray(self.ar)
        return 2.0 * self.sigma**2 / float(sample_rate_hz) / np.maximum(np.abs(A) ** 2, 1e-300)

    def to_dict(self) -> dict:
        return {"sigma": self.sigma, "order": self.order, "total_rms": self.total_rms, "colour": self.colour,
                "n_quiet": self.n_quiet, "source": self.source, "ar": list(self.ar)}


def free_fall_end_s(time_s, stroke_m, margin_s: float = 4e-3) -> float:
    """End of a drop's free fall: ``margin_s`` before the stroke first leaves its starting level.

    The starting level is the median of the first 5 % of the record (an offset of the transducer
    moves it); touchdown is where a 21-sample moving average first exceeds it by
    ``max(10 sigma_s, 1 % of the stroke's range)`` (``sigma_s`` the averaged noise, from the
    first difference's spread).  Returns the record's start when no free fall is seen."""
    t = np.asarray(time_s, dtype=np.float64)
    s = np.asarray(stroke_m, dtype=np.float64)
    if s.size < 50:
        return float(t[0])
    head = s[: max(10, s.size // 20)]
    level = float(np.median(head))
    d = np.diff(head)
    sig = 1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2.0)
    w = 21
    avg = np.convolve(s, np.ones(w) / w, mode="same")
    rng = float(np.max(avg[w:-w]) - level) if s.size > 3 * w else float(np.max(s) - level)
    thr = max(10.0 * sig / math.sqrt(w), 0.01 * max(rng, 0.0))
    above = np.flatnonzero(avg[w // 2:] > level + thr)
    if not above.size:
        return float(t[0])
    return max(float(t[0]), float(t[above[0] + w // 2]) - margin_s)


def _autocovariance(segments: Sequence[np.ndarray], max_lag: int) -> tuple[np.ndarray, int]:
    """Pooled biased autocovariance of the segments (each with its straight line removed)."""
    acc = np.zeros(max_lag + 1)
    n_total = 0
    for seg in segments:
        x = np.asarray(seg, dtype=np.float64)
        if x.size < 8:
            continue
        i = np.arange(x.size)
        x = x - np.polyval(np.polyfit(i, x, 1), i)
        for k in range(min(max_lag, x.size - 1) + 1):
            acc[k] += float(np.dot(x[: x.size - k], x[k:]))
        n_total += x.size
    return (acc / n_total if n_total else acc), n_total


def _levinson(r: np.ndarray, order: int) -> tuple[list, list]:
    """Levinson-Durbin recursion: AR coefficients and innovation variance for every order 0..``order``."""
    phis, vars_ = [np.zeros(0)], [float(r[0])]
    phi = np.zeros(0)
    v = float(r[0])
    for p in range(1, order + 1):
        if v <= 0:
            break
        k = (r[p] - float(np.dot(phi, r[1:p][::-1]))) / v
        if not np.isfinite(k) or abs(k) >= 1.0:
            break
        phi = np.concatenate([phi - k * phi[::-1], [k]])
        v = v * (1.0 - k * k)
        phis.append(phi.copy())
        vars_.append(v)
    return phis, vars_


def free_fall_mask(time_s, strokes) -> np.ndarray:
    """The samples of one drop's free fall: before :func:`free_fall_end_s` of the first leg to touch
    down (``strokes``: the legs' stroke records); none where there is no stroke."""
    t = np.asarray(time_s, dtype=np.float64)
    ends = [free_fall_end_s(t, s) for s in strokes]
    return t < min(ends) if ends else np.zeros(t.size, dtype=bool)


def estimate_noise(segments: Sequence, *, max_order: int = MAX_ORDER, fallback=None) -> ChannelNoise:
    """The AR noise model of one channel from its quiet ``segments`` (each a 1-D array).

    Each segment loses its least-squares straight line (the true signal of a free fall is constant
    or, with drag, nearly linear); the autocovariances of all segments are pooled; the order is the
    BIC minimiser ``n log v_p + p log n`` over ``0..max_order`` (capped at a tenth of the pooled
    samples).  With fewer than :data:`MIN_SAMPLES` quiet samples the white level of ``fallback``
    (a whole record, second-difference estimator) is returned with ``source = "second
    difference"``.  Raises :class:`PrepError` when there is neither."""
    segs = [np.asarray(s, dtype=np.float64).ravel() for s in segments]
    for s in segs:
        if not np.all(np.isfinite(s)):
            raise PrepError("noise model: a quiet segment holds NaN or infinity")
    r, n = _autocovariance(segs, max_order)
    if n < MIN_SAMPLES or r[0] <= 0:
        if fallback is None:
            raise PrepError(f"noise model: {n} quiet samples, fewer than {MIN_SAMPLES}, and no record to fall back on")
        sigma = noise_rms(fallback)
        return ChannelNoise(sigma=max(sigma, 1e-300), ar=(1.0,), total_rms=sigma, n_quiet=n, source="second difference")
    top = int(min(max_order, max(0, n // 10)))
    phis, vars_ = _levinson(r, top)
    bic = [n * math.log(max(v, 1e-300)) + p * math.log(n) for p, v in enumerate(vars_)]
    p = int(np.argmin(bic))
    ar = (1.0,) + tuple(float(-c) for c in phis[p])
    return ChannelNoise(sigma=math.sqrt(vars_[p]), ar=ar, total_rms=math.sqrt(float(r[0])), n_quiet=n)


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


def _scores(scores, what: str) -> np.ndarray:
    """``scores`` as a float ``(series, n, k)`` array (a ``(series, n)`` one gets ``k = 1``), or a ValueError naming ``what``."""
    g = np.asarray(scores, dtype=np.float64)
    if g.ndim == 2:
        g = g[..., None]
    if g.ndim != 3:
        raise ValueError(f"{what}: scores must be (series, n) or (series, n, k), got shape {g.shape}")
    return g


def long_run_covariance(scores, bandwidth: int | None = None) -> np.ndarray:
    """Newey-West (Bartlett kernel) long-run covariance of per-sample scores, summed over series.

    An addition (not in the paper): ``scores`` is ``(series, n, k)`` (or ``(series, n)`` for
    ``k = 1``), the contribution ``J_t r_t`` of each sample of each independent series to a
    least-squares problem's gradient.  Returns the ``k x k`` matrix

        Omega = sum_series sum_{|l| < L} (1 - |l| / L) sum_t g_t g_{t+l}^T,

    which equals ``sum g_t g_t^T`` for a white residual and grows with residual correlation the
    whitening filter did not remove (drift slower than the free fall it was estimated from).
    The sandwich ``A^-1 Omega A^-1`` (``A = J^T J``) is then the covariance of the estimate
    whatever that correlation.  ``bandwidth`` ``L`` defaults to a quarter of the series length
    (a fixed fraction, so drift correlated over a large part of the record is reached).
    """
    g = _scores(scores, "long_run_covariance")
    n = g.shape[1]
    lag_max = max(1, n // 4 if bandwidth is None else int(bandwidth))
    if lag_max > n:
        raise ValueError(f"long_run_covariance: bandwidth {lag_max} exceeds the series length {n}")
    size = 1 << int(math.ceil(math.log2(2 * n)))
    f = np.fft.rfft(g, size, axis=1)  # (series, freq, k)
    cross = np.einsum("sfi,sfj->fij", np.conj(f), f)  # summed over series
    c = np.fft.irfft(cross, size, axis=0)[:lag_max]  # c[l, i, j] = sum_t g_{t,i} g_{t+l,j}
    w = 1.0 - np.arange(lag_max) / lag_max
    omega = w[0] * c[0] + np.einsum("l,lij->ij", w[1:], c[1:] + np.transpose(c[1:], (0, 2, 1)))
    return 0.5 * (omega + omega.T)


def series_covariance(scores) -> np.ndarray:
    """Cluster covariance of per-sample scores over whole series: every lag counted, the series independent.

    An addition (not in the paper): ``scores`` as for :func:`long_run_covariance`.  Returns

        Omega = S / (S - 1) sum_series (sum_t g_t) (sum_t g_t)^T,

    the sandwich's middle for residual correlation of any length within a series (a drift as slow
    as the record itself, which the Bartlett kernel of :func:`long_run_covariance` weights down:
    half weight at an eighth of the record), valid when the ``S`` series are independent of one
    another.  ``S / (S - 1)`` is the usual small-sample factor.  With few series it is a noisy
    estimate (a chi-square of about ``S`` degrees of freedom), which is why it is only ever one of
    the errors the largest is taken of.
    """
    g = _scores(scores, "series_covariance")
    n_series = g.shape[0]
    if n_series < 2:
        raise ValueError(f"series_covariance: needs at least 2 series, got {n_series}")
    total = g.sum(axis=1)  # (series, k)
    return n_series / (n_series - 1) * (total.T @ total)
