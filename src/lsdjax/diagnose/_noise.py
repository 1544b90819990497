"""White-noise floor of a sampled signal, and the centred moving average the locate modules smooth with.

:func:`noise_rms` estimates the rms of the white sensor noise from the recording alone (the
diagnosis normalises every residual by it); :func:`_moving_average` is the zero-phase smoother
that the phase detection (:mod:`._phases`) and the band-smoothed spectra (:mod:`._spectra`)
share.  numpy only.
"""

from __future__ import annotations

import numpy as np

from ..data import noise_rms

__all__ = ["noise_rms"]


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
