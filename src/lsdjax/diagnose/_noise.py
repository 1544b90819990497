"""White-noise floor of a sampled signal, and the centred moving average the locate modules smooth with.

:func:`noise_rms` estimates the rms of the white sensor noise from the recording alone (the
diagnosis normalises every residual by it); :func:`_moving_average` is the zero-phase smoother
that the phase detection (:mod:`._phases`) and the band-smoothed spectra (:mod:`._spectra`)
share.  numpy only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["noise_rms"]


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
