"""Smooth switches used by every physics module (an addition to the paper).

The paper integrates sharp switches (cavitation onset, stick/slip, contact) with
MATLAB's ode45 and event restarts.  Here each switch is a smooth function with an
explicit width; the sharp model is the limit ``width -> 0``.  Keeping the
switches smooth makes the vector field differentiable everywhere, so gradients
through diffrax are well defined and an adaptive explicit solver resolves each
transition with a few short steps instead of an event restart.

All widths are in the units of the switched quantity and live in
:class:`lsdjax.params.Smoothing`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def step(x, width):
    """Smooth Heaviside ``H(x)``: logistic ``1 / (1 + exp(-x/width))``.

    Tends to the sharp step as ``width -> 0``; equals 1/2 at ``x = 0``.
    """
    return jax.nn.sigmoid(x / width)


def positive_part(x, width):
    """Smooth ``max(x, 0)``: ``width * softplus(x / width)``.

    Error against the sharp form is at most ``width * ln 2`` (at ``x = 0``).
    """
    return width * jax.nn.softplus(x / width)


def abs_(x, width):
    """Smooth ``|x|``: ``sqrt(x**2 + width**2)`` (never below ``width``)."""
    return jnp.sqrt(x * x + width * width)


def sign(x, width):
    """Smooth ``sign(x)``: ``tanh(x / width)``."""
    return jnp.tanh(x / width)


def signed_square(x, width):
    """Smooth ``x * |x|`` (the turbulent-loss nonlinearity): ``x * sqrt(x**2 + width**2)``."""
    return x * jnp.sqrt(x * x + width * width)


def unit_ramp(x, width):
    """Smooth ``clip(x, 0, 1)``: difference of two softplus ramps of width ``width``."""
    return positive_part(x, width) - positive_part(x - 1.0, width)


def gated_positive(x, width):
    """Smooth ``max(x, 0)`` that is exactly 0 at ``x = 0``: ``x * sigmoid(x / width)``.

    Dips to at most ``-0.28 width`` just below zero. Used where a softplus's
    ``width * ln 2`` offset at zero would be a spurious force (contact, stops).
    """
    return x * jax.nn.sigmoid(x / width)


def saturate(x, width):
    """Smooth ``min(x, 1)`` for ``x >= 0``: ``x - positive_part(x - 1)``; 0 at 0."""
    return x - positive_part(x - 1.0, width)


def ramp(x, width):
    """C1 ``max(x, 0)`` that is exact outside ``(0, width)``: 0 for ``x <= 0``, ``x`` for ``x >= width``.

    In between the cubic ``2 x^2 / w - x^3 / w^2`` joins the two with matching
    value and slope. Used for one-sided contacts (end stops, the ground's
    non-negative normal force), where any force outside contact would be spurious.
    """
    inner = 2.0 * x * x / width - x**3 / width**2
    return jnp.where(x <= 0.0, 0.0, jnp.where(x >= width, x, inner))


def clip_symmetric(x, half_width, width):
    """Smooth ``clip(x, -a, a)`` with ``a = half_width >= 0``: ``(sqrt((x+a)^2+w^2) - sqrt((x-a)^2+w^2)) / 2``.

    Exactly 0 for every ``x`` when ``a = 0`` (so a freeplay of zero is exactly no freeplay);
    within ``w^2 / (4 |x -+ a|)`` of the sharp clip away from the corners.
    """
    return 0.5 * (jnp.sqrt((x + half_width) ** 2 + width * width) - jnp.sqrt((x - half_width) ** 2 + width * width))


def clip_symmetric_slope(x, half_width, width):
    """``d clip_symmetric / dx`` (1 inside the band, 0 outside, smooth)."""
    return 0.5 * ((x + half_width) / jnp.sqrt((x + half_width) ** 2 + width * width)
                  - (x - half_width) / jnp.sqrt((x - half_width) ** 2 + width * width))
