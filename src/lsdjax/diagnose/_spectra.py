"""The residual's spectrum against the white-noise floor (numpy only).

:func:`residual_spectrum` is the band-smoothed one-sided PSD (Tukey-windowed periodogram) of a
signal; :func:`_spectrum_stat` condenses a residual's spectrum into a :class:`SpectrumStat`: its
peak, refined on a zero-padded periodogram, and the band where it exceeds :data:`BAND_FACTOR`
times the noise floor ``2 sigma^2 / fs``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._noise import _moving_average

__all__ = ["BAND_FACTOR", "SpectrumStat", "residual_spectrum"]

#: Amplitude ratio over the noise floor that defines the reported spectral band.
BAND_FACTOR = 3.0


@dataclass
class SpectrumStat:
    """Residual spectrum against the noise floor and the measured signal.

    ``peak_hz``: centre of the residual's spectral peak: the maximum of the band-smoothed
    PSD, refined on the 16x zero-padded periodogram by a least-squares parabola over the
    peak's half-maximum width ``peak_width_hz`` (a broad peak is a short transient or a
    drift; for a short decaying burst the centre can sit slightly below its carrier
    frequency); ``peak_ratio``: residual ASD / noise-floor ASD there (smoothed);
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


def _spectrum_stat(r: np.ndarray, m: np.ndarray, fs: float, sigma: float, smooth_bins: int, noise=None) -> SpectrumStat:
    """The residual's spectral peak against the noise floor: flat ``2 sigma^2 / fs``, or the modelled
    noise's spectrum (:meth:`lsdjax.data.ChannelNoise.psd`) when ``noise`` is given; the peak is
    where the residual stands highest above that floor."""
    n = r.size
    f, pr = residual_spectrum(r, fs, smooth_bins)
    _, pm = residual_spectrum(m, fs, smooth_bins)
    floor = noise.psd(f, fs) if noise is not None else np.full(f.shape, 2.0 * sigma * sigma / fs)
    k = int(np.argmax(pr / np.maximum(floor, 1e-300)))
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
    ratio = math.sqrt(pr[k] / floor[k]) if floor[k] > 0 else math.inf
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
