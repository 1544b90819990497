"""Transducer dynamics: sensor low-pass and delay, or a second-order transducer (candidate missing effects).

Addition.  Not part of the vector field: an *observation* model applied to the simulated
channels before they are compared with (or written as) recordings.  Each sensor kind gets a
first-order low-pass of time constant ``tau`` (load cells, accelerometer, stroke LVDT), and
all channels a common acquisition delay ``d``::

    y[n] = a y[n-1] + (1 - a) x[n],   a = exp(-dt / tau)     (exact for a piecewise-constant input)
    y(t) -> y(t - d)                                          (linear interpolation; y(t<t0) = y(t0))

``tau = 0`` gives ``a = 0`` and ``d = 0`` the identity (to rounding: the interpolation at the
sample times themselves): the paper's ideal sensors.

A second form, :class:`TransducerResonance` (the catalogue's ``transducer_resonance``): a load
cell or accelerometer is a mass on a spring, a second-order low-pass of natural period
``tau_2 = 1 / (2 pi f_n)`` and damping ratio ``zeta`` per sensor kind (forces, acceleration)::

    tau_2^2 y'' + 2 zeta tau_2 y' + y = x

discretised by the bilinear (Tustin) transform on the record's sample grid, which is the
identity exactly at ``tau_2 = 0`` and keeps the filter stable for any ``tau_2`` and
``zeta > 0``; an underdamped transducer rings at ``f_n`` after the touchdown transient, an
overdamped one lags like the first-order form.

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


def second_order_low_pass(x, dt_s, period_s, damping_ratio):
    """``tau^2 y'' + 2 zeta tau y' + y = x`` by the bilinear transform (starts at rest at ``x[0]``).

    Addition (an observation model).  With ``a = (2 tau / dt)^2`` and ``b = 4 zeta tau / dt`` the
    recursion runs on the deviation ``e = y - x`` (the transform of ``H(s) - 1``)::

        (1 + a + b) e[n] = -(a + b) x[n] + 2a x[n-1] + (b - a) x[n-2] - (2 - 2a) e[n-1] - (1 + a - b) e[n-2]

    so ``tau = 0`` gives ``e = 0`` and ``y = x`` exactly (the filter's own recursion has a double
    pole at ``z = -1`` there, on which rounding would grow).
    """
    a = (2.0 * period_s / dt_s) ** 2
    b = 4.0 * damping_ratio * period_s / dt_s
    d0 = 1.0 + a + b

    def step(carry, xn):
        x1, x2, e1, e2 = carry
        e = (-(a + b) * xn + 2.0 * a * x1 + (b - a) * x2 - (2.0 - 2.0 * a) * e1 - (1.0 + a - b) * e2) / d0
        return (xn, x1, e, e1), e

    zero = jnp.zeros_like(x[0])
    _, e = jax.lax.scan(step, (x[0], x[0], zero, zero), x)
    return x + e


RESONANT_CHANNELS = {"main_force_N": "force", "aux_force_N": "force", "accel_m_s2": "accel"}


class TransducerResonance(eqx.Module):
    """Second-order force transducers and accelerometer: natural periods (s) and damping ratios per sensor kind."""

    force_period_s: jnp.ndarray = parameter(0.0)
    force_damping_ratio: jnp.ndarray = parameter(0.7)
    accel_period_s: jnp.ndarray = parameter(0.0)
    accel_damping_ratio: jnp.ndarray = parameter(0.7)

    name: ClassVar[str] = "transducer_resonance"
    equations: ClassVar[str] = "addition (observation model)"
    parameters: ClassVar[dict] = {
        "force_period_s": (0.0, 2.0e-3, 0.0, "s"),
        "force_damping_ratio": (0.03, 3.0, 0.7, "-"),
        "accel_period_s": (0.0, 2.0e-3, 0.0, "s"),
        "accel_damping_ratio": (0.03, 3.0, 0.7, "-"),
    }
    signature: ClassVar[str] = ("drops only; one sensor kind rings at its natural frequency after the touchdown "
                                "transient (or lags, when overdamped), the kinematics and other sensors unchanged, every leg")

    def observe(self, t_s, outputs: dict) -> dict:
        """Return ``outputs`` with the force and acceleration channels through their second-order transducers."""
        dt = t_s[1] - t_s[0]
        out = dict(outputs)
        for ch, kind in RESONANT_CHANNELS.items():
            if ch in out:
                out[ch] = second_order_low_pass(out[ch], dt, getattr(self, f"{kind}_period_s"), getattr(self, f"{kind}_damping_ratio"))
        return out


class SensorChain(eqx.Module):
    """Several observation models applied in order (a campaign or a pair with more than one sensor effect)."""

    models: tuple

    def observe(self, t_s, outputs: dict) -> dict:
        for m in self.models:
            outputs = m.observe(t_s, outputs)
        return outputs
