"""Transducer dynamics: sensor low-pass and delay (a candidate missing effect).

Addition.  Not part of the vector field: an *observation* model applied to the simulated
channels before they are compared with (or written as) recordings.  Each sensor kind gets a
first-order low-pass of time constant ``tau`` (load cells, accelerometer, stroke LVDT), and
all channels a common acquisition delay ``d``::

    y[n] = a y[n-1] + (1 - a) x[n],   a = exp(-dt / tau)     (exact for a piecewise-constant input)
    y(t) -> y(t - d)                                          (linear interpolation; y(t<t0) = y(t0))

``tau = 0`` gives ``a = 0`` and ``d = 0`` the identity (to rounding: the interpolation at the
sample times themselves): the paper's ideal sensors.

Signature: drops only (the quasi-static test is far too slow to show a millisecond lag);
the recorded peaks are later and, for the fast touchdown transient, lower than the model's;
the residual is largest where the signal changes fastest (touchdown), proportional to the
signal's derivative, in every leg.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp

from ._effect import parameter

CHANNELS = {"stroke_m": "stroke_lag_s", "main_force_N": "force_lag_s", "aux_force_N": "force_lag_s", "accel_m_s2": "accel_lag_s"}


def low_pass(x, dt_s, tau_s):
    """First-order low-pass of a uniformly sampled signal (starts at rest at ``x[0]``)."""
    a = jnp.exp(-dt_s / jnp.maximum(tau_s, 1e-30))

    def step(y, xn):
        y = a * y + (1.0 - a) * xn
        return y, y

    _, y = jax.lax.scan(step, x[0], x)
    return y


def delay(t_s, x, delay_s):
    """``x(t - d)`` by linear interpolation, held at ``x[0]`` before the record starts."""
    return jnp.interp(t_s - delay_s, t_s, x)


class TransducerDynamics(eqx.Module):
    """Per-sensor-kind time constants (s) and a common delay (s)."""

    stroke_lag_s: jnp.ndarray = parameter(0.0)
    force_lag_s: jnp.ndarray = parameter(0.0)
    accel_lag_s: jnp.ndarray = parameter(0.0)
    delay_s: jnp.ndarray = parameter(0.0)

    name: ClassVar[str] = "transducer_dynamics"
    equations: ClassVar[str] = "addition (observation model)"
    parameters: ClassVar[dict] = {
        "stroke_lag_s": (0.0, 5.0e-3, 0.0, "s"),
        "force_lag_s": (0.0, 5.0e-3, 0.0, "s"),
        "accel_lag_s": (0.0, 5.0e-3, 0.0, "s"),
        "delay_s": (0.0, 2.0e-3, 0.0, "s"),
    }
    signature: ClassVar[str] = ("drops only; recorded transients later and lower than the model's, residual "
                                "proportional to the signal's rate, largest at touchdown, every leg")

    def observe(self, t_s, outputs: dict) -> dict:
        """Return ``outputs`` with the sensed channels filtered and delayed (others untouched)."""
        dt = t_s[1] - t_s[0]
        out = dict(outputs)
        for ch, field in CHANNELS.items():
            if ch in out:
                out[ch] = delay(t_s, low_pass(out[ch], dt, getattr(self, field)), self.delay_s)
        return out
