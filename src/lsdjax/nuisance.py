"""Transducer nuisances: zero offsets and gain errors profiled out of a residual, under a noise model.

Addition (the paper has no sensor model).  A recorded channel is modelled as

    measured = gain * true + offset + noise,

with one ``offset`` per recorded series (a rig re-zeroes its transducers before every test) and
one ``gain`` per transducer, shared by all the tests it recorded (a calibration error does not
change between drops).  The noise is coloured as :class:`lsdjax.data.ChannelNoise` says: every
residual is whitened by the channel's filter ``a / sigma`` first, so the least-squares problem
below is the maximum-likelihood one under that noise model.

Both nuisances enter linearly, so for given physics they have a closed form (variable
projection): with ``W`` the whitening, ``u = W 1`` and ``P`` the projection orthogonal to ``u``
along time,

    gain   = sum_c <P W m_c, P W y_c> / sum_c <P W m_c, P W m_c>     (sum over the tests c)
    offset = <u, W y_c - gain W m_c> / <u, u>
    r_c    = gain P W m_c - P W y_c                                   (the profiled residual)

and the physics' least squares works on ``r`` alone: its Jacobian, taken through these formulas,
is the exact Jacobian of the profiled problem.  The free fall before touchdown, where the true
stroke and forces are constant, pins the offsets; the kinematics (stroke and acceleration against
the forces through the momentum balance) pin a force gain.  Everything here takes ``xp`` (``numpy``
on the host, ``jax.numpy`` traced), and arrays whose last axis is time.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .data import long_run_covariance

__all__ = ["Nuisances", "GAIN_BOUNDS", "whiten", "profile", "nuisance_estimates"]

GAIN_BOUNDS = (0.5, 2.0)  # a profiled gain is clipped here: outside it, a transducer is broken, not miscalibrated


@dataclasses.dataclass(frozen=True)
class Nuisances:
    """Which nuisances a problem profiles: ``offsets`` on every channel, ``gains`` on the channels
    named (force channels by default).  ``Nuisances.none()`` is the plain white-noise residual."""

    offsets: bool = True
    gains: tuple = ("main_force_N", "aux_force_N")

    @classmethod
    def none(cls) -> "Nuisances":
        return cls(offsets=False, gains=())

    def gain_on(self, channel: str) -> bool:
        return channel in self.gains

    def describe(self) -> str:
        parts = []
        if self.offsets:
            parts.append("a zero offset on every recorded series")
        if self.gains:
            parts.append("a gain on every " + ", ".join(self.gains) + " transducer")
        return " and ".join(parts) if parts else "no transducer nuisances"


def whiten(x, filt, xp=np):
    """``sum_k filt[..., k] x[..., t - k]`` along the last axis (samples before the start taken as 0).

    ``filt`` has one filter per series (``x``'s leading axes), already divided by the noise's
    ``sigma`` (:meth:`lsdjax.data.ChannelNoise.filter`); a filter ``(1/sigma, 0, ...)`` is the plain
    white-noise normalisation.  Traced (``xp`` is ``jax.numpy``) it is one grouped convolution, so
    the compiled program's size does not grow with the number of taps."""
    if xp is not np:
        return _whiten_traced(x, filt)
    n = x.shape[-1]
    taps = filt.shape[-1]
    out = x * filt[..., :1]
    for k in range(1, taps):
        if k >= n:
            break
        shifted = xp.concatenate([xp.zeros(x.shape[:-1] + (k,), dtype=x.dtype), x[..., : n - k]], axis=-1)
        out = out + shifted * filt[..., k:k + 1]
    return out


def _whiten_traced(x, filt):
    """:func:`whiten` as a depthwise causal convolution (one filter per series) for ``jax.numpy`` arrays."""
    import jax.numpy as jnp
    from jax import lax

    lead, n, taps = x.shape[:-1], x.shape[-1], filt.shape[-1]
    filt = jnp.broadcast_to(filt, lead + (taps,))
    series = int(np.prod(lead, dtype=int))
    lhs = jnp.reshape(x, (1, series, n))
    rhs = jnp.reshape(filt, (series, 1, taps))[..., ::-1]  # the convolution is a correlation: flip the filter
    out = lax.conv_general_dilated(lhs, rhs, window_strides=(1,), padding=[(taps - 1, 0)], feature_group_count=series,
                                   dimension_numbers=("NCH", "OIH", "NCH"))
    return jnp.reshape(out, lead + (n,))


def _dot(a, b, xp):
    return xp.sum(a * b, axis=-1, keepdims=True)


def profile(model, measured, filt, weight, *, offset: bool, gain: bool, xp=np):
    """The whitened residual with the nuisances profiled out; and the gain and offsets.

    ``model``, ``measured``: ``(tests, ..., n)``; ``filt``: ``(tests, ..., taps)``; ``weight``:
    ``(tests, ...)``, 0 where a series is missing (its residual is 0 and it does not inform the
    gain).  The gain is shared along the first axis (the tests) and returned with shape ``(1, ...)``;
    offsets have ``model``'s shape less time.  Returns ``(residual, gain, offset)``."""
    w = weight[..., None]
    mw = whiten(model, filt, xp)
    yw = whiten(measured, filt, xp)
    if offset:
        u = whiten(xp.ones_like(model), filt, xp)
        uu = _dot(u, u, xp)
        pm = mw - u * _dot(u, mw, xp) / uu
        py = yw - u * _dot(u, yw, xp) / uu
    else:
        pm, py = mw, yw
    if gain:
        num = xp.sum(w * _dot(pm, py, xp), axis=0, keepdims=True)
        den = xp.sum(w * _dot(pm, pm, xp), axis=0, keepdims=True)
        ok = den > 1e-300
        g = xp.where(ok, num / xp.where(ok, den, 1.0), 1.0)
        g = xp.clip(g, *GAIN_BOUNDS)
    else:
        g = xp.ones_like(xp.sum(w, axis=0, keepdims=True))
    r = (g * pm - py) * w
    if offset:
        o = (_dot(u, yw - g * mw, xp) / uu)[..., 0]
    else:
        o = xp.zeros(model.shape[:-1], dtype=model.dtype)
    return r, g[..., 0], o


def nuisance_estimates(model, measured, filt, weight, *, offset: bool, gain: bool) -> dict:
    """The profiled gain and offsets of one channel with their standard errors (numpy, host side).

    Standard errors are those of the linear nuisances for the physics held fixed (conditional),
    from the normal equations of the whitened problem, scaled by the channel's reduced chi-square
    when it exceeds 1 (an underestimated noise level widens them, never narrows them), and by the
    long-run variance inflation of each nuisance's scores over the channel's series
    (:func:`lsdjax.data.long_run_covariance` against the plain sum of squares, when above 1):
    residual correlation the whitening did not remove (drift slower than the free fall) widens
    them too.  Drift slower than the record itself is indistinguishable from an offset: the
    offset estimate is then the zero plus the drift's mean over the record (docs/noise.md).
    Returns ``{"gain": (1, ...) array, "gain_se": ..., "offset": (tests, ...), "offset_se": ...}``
    (standard errors NaN for a missing series)."""
    model, measured, filt, weight = (np.asarray(x, dtype=np.float64) for x in (model, measured, filt, weight))
    r, g, o = profile(model, measured, filt, weight, offset=offset, gain=gain, xp=np)
    w = weight[..., None]
    n = model.shape[-1]
    mw = whiten(model, filt)
    u = whiten(np.ones_like(model), filt)
    uu = _dot(u, u, np)[..., 0]
    pm = mw - u * _dot(u, mw, np) / _dot(u, u, np) if offset else mw
    k_series = float(np.sum(weight > 0))
    n_par = k_series * (1 if offset else 0) + (np.sum(np.any(weight > 0, axis=0)) if gain else 0)
    dof = max(k_series * n - n_par, 1.0)
    s2 = max(float(np.sum(r * r)) / dof, 1.0)
    valid = (weight > 0).reshape(-1)
    out = {"gain": g, "offset": o}
    if gain:
        den = np.sum(w * _dot(pm, pm, np), axis=0)[..., 0]
        var_g = np.where(den > 0, s2 / np.where(den > 0, den, 1.0), np.nan) * _inflation(pm * r, valid)
        out["gain_se"] = np.sqrt(var_g)[None]
    else:
        var_g = np.zeros(g.shape[1:])
        out["gain_se"] = np.full(g.shape, np.nan)
    if offset:
        # offset_c = <u, y_c - g m_c>/<u,u>: its variance is the white part s2/<u,u> plus the gain's, carried by <u, W m_c>
        um = _dot(u, mw, np)[..., 0]
        var_o = s2 * _inflation(u * r, valid) / uu + (um / uu) ** 2 * var_g
        out["offset_se"] = np.where(weight > 0, np.sqrt(var_o), np.nan)
    else:
        out["offset_se"] = np.full(o.shape, np.nan)
    return out


def _inflation(scores, valid) -> float:
    """The long-run variance of a nuisance's scores ``(series..., n)`` over the valid series, against
    their plain sum of squares (>= 1): ``1`` for a white residual, larger for residual correlation."""
    g = np.asarray(scores, dtype=np.float64).reshape(-1, np.shape(scores)[-1])[valid]
    plain = float(np.sum(g * g))
    if g.shape[0] == 0 or plain <= 0.0:
        return 1.0
    return max(1.0, float(long_run_covariance(g)[0, 0]) / plain)
