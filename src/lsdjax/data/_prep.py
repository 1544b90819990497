"""Signal preparation: smoothing/differentiation of stroke, and residual measures.

* :func:`savgol_stroke_velocity` -- Savitzky-Golay smoothed stroke and its
  time derivative (the piston velocity), as the paper prepares the measured
  stroke (polynomial order 2, window 31 samples at 5 kHz).
* :func:`rrms` -- the paper's relative RMS error (eq. 40, reconstructed).
* :func:`residual_table` / :func:`format_residual_table` -- one row per
  (test, channel) for reports.

All functions take and return numpy float64 arrays / Python floats and raise
:class:`~lsdjax.data.PrepError` (a :class:`ValueError`) for unusable input.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

import numpy as np
from scipy.signal import savgol_filter

from ._errors import PrepError

__all__ = [
    "savgol_stroke_velocity",
    "rrms",
    "ResidualRow",
    "residual_table",
    "format_residual_table",
]


def _vector(x: Any, name: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise PrepError(f"{name}: not a numeric array ({exc})") from None
    return a


def _check_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise PrepError(f"{name} must be an integer, got {value!r}")
    return int(value)


def savgol_stroke_velocity(
    time_s: Any,
    stroke_m: Any,
    window: int = 31,
    polyorder: int = 2,
    *,
    rate_tolerance: float = 0.01,
) -> tuple[np.ndarray, np.ndarray]:
    """Savitzky-Golay smoothed stroke and its first time derivative.

    Fits, at every sample, a least-squares polynomial of degree ``polyorder``
    to the ``window`` samples centred on it (``scipy.signal.savgol_filter``)
    and returns that polynomial's value and slope there.  The slope uses
    ``delta`` = the mean sample period ``(t[-1] - t[0]) / (n - 1)``, so the
    velocity is in m/s.  The paper's choice is ``polyorder=2``,
    ``window=31`` at 5 kHz (a 6 ms window).

    Edges: ``mode='interp'`` -- for the first and last ``window // 2``
    samples, where a centred window does not fit, the polynomial fitted to
    the first (last) ``window`` samples is evaluated at each edge sample.
    No padding or extrapolated data is invented, but the edge values are
    less smoothed and their derivative error is larger than in the interior.

    Bias: the filter is exact for polynomials of degree <= ``polyorder``.
    For ``polyorder`` 1 or 2 the interior derivative is the least-squares
    slope ``sum_k k s_k / (h sum_k k^2)`` over ``k = -m..m`` (``m = window //
    2``, ``h`` the period), which on ``sin(2 pi f t)`` is attenuated by the
    relative amount ``(2 pi f h)^2 (3 m^2 + 3 m - 1) / 30`` to leading order:
    0.38 % at 10 Hz and 0.095 % at 5 Hz for window 31 at 5 kHz.

    Parameters
    ----------
    time_s, stroke_m:
        1-D arrays of one length, finite; ``time_s`` strictly increasing and
        uniform: every step within ``rate_tolerance`` (relative, default 1 %,
        as the exchange format allows for drop files) of the mean step.
    window:
        Odd number of samples, ``polyorder < window <= len(stroke_m)``.
    polyorder:
        Polynomial degree, ``>= 1`` (a derivative of a degree-0 fit is zero).

    Returns
    -------
    (stroke_smooth_m, velocity_m_s): two new float64 arrays, same length.

    Raises
    ------
    PrepError
        For mismatched or non-1-D arrays, non-finite values, non-uniform or
        non-increasing time, or an unusable ``window``/``polyorder``.
    """
    t = _vector(time_s, "time_s")
    s = _vector(stroke_m, "stroke_m")
    window = _check_int(window, "window")
    polyorder = _check_int(polyorder, "polyorder")
    if t.ndim != 1 or s.ndim != 1:
        raise PrepError(f"time_s and stroke_m must be 1-D, got shapes {t.shape} and {s.shape}")
    if t.shape != s.shape:
        raise PrepError(f"time_s and stroke_m differ in length: {t.size} and {s.size}")
    if not (np.isfinite(t).all() and np.isfinite(s).all()):
        raise PrepError("time_s and stroke_m must be finite (no NaN or infinity)")
    if polyorder < 1:
        raise PrepError(f"polyorder must be >= 1 to give a derivative, got {polyorder}")
    if window % 2 == 0:
        raise PrepError(f"window must be odd (centred on the sample), got {window}")
    if window <= polyorder:
        raise PrepError(f"window ({window}) must be larger than polyorder ({polyorder})")
    if window > s.size:
        raise PrepError(f"window ({window}) is longer than the signal ({s.size} samples)")
    dt = np.diff(t)
    if not (dt > 0).all():
        i = int(np.flatnonzero(~(dt > 0))[0])
        raise PrepError(f"time_s must be strictly increasing; sample {i + 1} is not after sample {i}")
    h = float(t[-1] - t[0]) / (t.size - 1)
    dev = np.abs(dt / h - 1.0)
    if dev.max() > rate_tolerance:
        i = int(np.argmax(dev))
        raise PrepError(
            f"time_s is not uniformly sampled: step {i} is {dt[i]:.6g} s against a mean of {h:.6g} s "
            f"({100 * dev[i]:.3g} % off; limit {100 * rate_tolerance:g} %)"
        )
    smooth = savgol_filter(s, window, polyorder, deriv=0, mode="interp")
    velocity = savgol_filter(s, window, polyorder, deriv=1, delta=h, mode="interp")
    return np.asarray(smooth, dtype=np.float64), np.asarray(velocity, dtype=np.float64)


def _pow2_scale(*arrays: np.ndarray) -> float:
    """A power of two near the largest magnitude: scaling by it is exact."""
    m = max(float(np.max(np.abs(a))) for a in arrays)
    if m == 0.0:
        return 1.0
    return math.ldexp(1.0, math.frexp(m)[1])


def _pair(model: Any, measured: Any) -> tuple[np.ndarray, np.ndarray]:
    u_mod = _vector(model, "model")
    u_exp = _vector(measured, "measured")
    if u_mod.shape != u_exp.shape:
        raise PrepError(f"model and measured differ in shape: {u_mod.shape} and {u_exp.shape}")
    if u_exp.size == 0:
        raise PrepError("model and measured are empty")
    if not (np.isfinite(u_mod).all() and np.isfinite(u_exp).all()):
        raise PrepError("model and measured must be finite (no NaN or infinity)")
    return u_mod, u_exp


def rrms(model: Any, measured: Any) -> float:
    """Relative RMS error of a model signal against a measured one (a fraction).

    This is the paper's eq. (40), *reconstructed*: the equation itself was
    lost in the PDF extraction, and the text defines it as the RMS of the
    residual relative to the RMS of the measurement.  Precisely, for samples
    ``i = 1..n`` at common times ``t_i``::

        RRMS = sqrt( sum_i (U_mod(t_i) - U_exp(t_i))**2  /  sum_i U_exp(t_i)**2 )

    (the ``1/n`` of both mean squares cancels).  It is 0 for a perfect model
    and 1 for a model that is identically zero or, e.g., twice the
    measurement; reports multiply by 100 to print percent.  Both arrays are
    first scaled by the same power of two, which is exact, so the value does
    not overflow for large signals and ``rrms(2 * x, x) == 1.0`` exactly.

    Raises :class:`PrepError` for arrays of different shape, empty arrays,
    non-finite values, or an all-zero measurement (RRMS undefined).
    """
    u_mod, u_exp = _pair(model, measured)
    scale = _pow2_scale(u_mod, u_exp)
    r = (u_mod - u_exp).ravel() / scale
    e = u_exp.ravel() / scale
    den = float(np.dot(e, e))
    if den == 0.0:
        raise PrepError("the measured signal is all zeros: RRMS is undefined")
    return math.sqrt(float(np.dot(r, r)) / den)


class ResidualRow(NamedTuple):
    """One line of a residual table."""

    test_id: str
    channel: str
    rrms: float  # fraction (multiply by 100 for percent)
    rms_residual: float  # sqrt(mean((model - measured)^2)), in the channel's unit
    n: int  # number of samples compared


def residual_table(
    pairs: Mapping[tuple[str, str], tuple[Any, Any]] | Iterable[tuple[tuple[str, str], tuple[Any, Any]]],
) -> list[ResidualRow]:
    """One :class:`ResidualRow` per ``(test_id, channel) -> (model, measured)``.

    Rows keep the mapping's order.  ``rrms`` is :func:`rrms` (a fraction),
    ``rms_residual = sqrt(mean((model - measured)**2))`` in the channel's own
    unit, ``n`` the number of samples.  Raises :class:`PrepError` (naming the
    test and channel) for any pair :func:`rrms` refuses.
    """
    items = pairs.items() if isinstance(pairs, Mapping) else pairs
    rows: list[ResidualRow] = []
    for key, value in items:
        test_id, channel = key
        model, measured = value
        try:
            u_mod, u_exp = _pair(model, measured)
            rel = rrms(u_mod, u_exp)
        except PrepError as exc:
            raise PrepError(f"test {test_id!r}, channel {channel!r}: {exc}") from None
        d = (u_mod - u_exp).ravel()
        scale = _pow2_scale(d)
        rms = scale * math.sqrt(float(np.dot(d / scale, d / scale)) / d.size)
        rows.append(ResidualRow(str(test_id), str(channel), rel, rms, int(d.size)))
    return rows


def format_residual_table(rows: Iterable[ResidualRow]) -> str:
    """A markdown table of residual rows (RRMS in percent)."""
    lines = [
        "| test | channel | RRMS (%) | RMS residual | n |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    for r in rows:
        lines.append(f"| {r.test_id} | {r.channel} | {100 * r.rrms:.2f} | {r.rms_residual:.4g} | {r.n} |")
    return "\n".join(lines) + "\n"
