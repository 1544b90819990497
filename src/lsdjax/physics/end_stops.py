"""Damper end stops (an addition; the paper does not model them).

The stroke of the real damper is bounded by the top-out at full extension
(``s_p = 0``) and the bottom-out where chamber 1 is empty
(``s_p = V01 / A_P1 = 90.1 mm``).  A stiff one-sided penalty spring with
damping, C1-smooth over a width ``w`` (:func:`lsdjax.physics.smooth.ramp`), keeps the
model inside; it is exactly zero inside the stroke range, so in normal landings it
carries nothing.
Force is compression positive.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import smooth


def force_N(stroke_m, velocity_m_s, max_stroke_m, stiffness_N_m, damping_N_s_m, width_m):
    """Top-out (``s < 0``, tension) and bottom-out (``s > s_max``, compression) forces."""
    over_extension = smooth.ramp(-stroke_m, width_m)
    over_compression = smooth.ramp(stroke_m - max_stroke_m, width_m)
    engaged = jnp.minimum((over_extension + over_compression) / width_m, 1.0)
    return stiffness_N_m * (over_compression - over_extension) + damping_N_s_m * engaged * velocity_m_s


from ._effect import Effect  # noqa: E402


class EndStops(Effect):
    """Top-out and bottom-out stops of the damper (addition)."""

    name = "end_stops"
    equations = "addition"
    ports = ("damper_force_N",)

    def __call__(self, ctx, state, params):
        c, w = params.constants, params.smoothing
        f = force_N(ctx["stroke_m"], ctx["velocity_m_s"], ctx["max_stroke_m"], c.end_stop_stiffness_N_m, c.end_stop_damping_N_s_m, w.end_stop_width_m)
        return {"damper_force_N": f, "end_stop_force_N": f}, state
