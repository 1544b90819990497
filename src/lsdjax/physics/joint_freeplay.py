"""Freeplay (clearance) in the strut joints (candidate missing effects).

Addition.  A pin joint with a radial clearance lets its strut change length by the gap
before it carries load.

* :class:`MainJointFreeplay` - the main strut: from the hanging (extended) position the
  first ``g`` of geometric shortening takes up the slack, then the damper strokes:
  ``s_damper = s - clamp(s, 0, g)`` (smooth; the slack is taken up once, since the
  strut stays in compression through the landing; backlash on unloading is not modelled).
  Signature (measured, 0.10 m drop, ``g = 1.5`` mm): drops only; the touchdown spike of the
  body acceleration is halved (33 against 71 m/s^2), the peak main force 2 % higher and 3 ms
  later, the damper's peak stroke 0.3 mm larger; every leg, both conditions.
* :class:`AuxJointFreeplay` - the aux strut, loaded both ways: a dead band of total width
  ``g`` centred on the free length, ``s_eff = s - clip(s, -g/2, g/2)``.  Signature (measured, ``g = 2`` mm): drops only; at touchdown the main strut alone takes the
  load until the aux dead band closes: a main-force spike (-5.9 kN against a -3.9 kN peak) and
  a higher acceleration spike (88 against 71 m/s^2); the aux force is offset afterwards.

The smooth clip (:func:`lsdjax.physics.smooth.clip_symmetric`, width 10 um) is exactly zero
for a zero gap, so ``g = 0`` is exactly the paper's joints.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from . import smooth
from ._effect import Effect, parameter

CORNER_WIDTH_M = 1.0e-5


class MainJointFreeplay(Effect):
    """Slack ``g`` (m) in the main strut's joints."""

    gap_m: jnp.ndarray = parameter(0.0)

    name: ClassVar[str] = "main_joint_freeplay"
    equations: ClassVar[str] = "addition"
    ports: ClassVar[tuple[str, ...]] = ("main_stroke_m", "main_velocity_m_s")
    parameters: ClassVar[dict] = {"gap_m": (0.0, 5.0e-3, 0.0, "m")}
    signature: ClassVar[str] = ("drops only; touchdown acceleration spike halved, peak force slightly higher and later, "
                                "every leg and condition")

    def modify(self, ctx, state, params):
        half = 0.5 * self.gap_m
        x = ctx["main_stroke_m"] - half
        # minus its value at s = 0, so the hanging strut starts exactly at zero stroke
        taken = smooth.clip_symmetric(x, half, CORNER_WIDTH_M) - smooth.clip_symmetric(-half, half, CORNER_WIDTH_M)
        rate = smooth.clip_symmetric_slope(x, half, CORNER_WIDTH_M) * ctx["main_velocity_m_s"]
        return {"main_stroke_m": -taken, "main_velocity_m_s": -rate}


class AuxJointFreeplay(Effect):
    """Dead band of total width ``g`` (m) in the aux strut's joints."""

    gap_m: jnp.ndarray = parameter(0.0)

    name: ClassVar[str] = "aux_joint_freeplay"
    equations: ClassVar[str] = "addition"
    ports: ClassVar[tuple[str, ...]] = ("aux_stroke_m", "aux_velocity_m_s")
    parameters: ClassVar[dict] = {"gap_m": (0.0, 5.0e-3, 0.0, "m")}
    signature: ClassVar[str] = ("drops only; a main-force spike at touchdown while the aux dead band closes, aux force "
                                "offset afterwards")

    def modify(self, ctx, state, params):
        half = 0.5 * self.gap_m
        s = ctx["aux_stroke_m"]
        return {"aux_stroke_m": -smooth.clip_symmetric(s, half, CORNER_WIDTH_M),
                "aux_velocity_m_s": -smooth.clip_symmetric_slope(s, half, CORNER_WIDTH_M) * ctx["aux_velocity_m_s"]}
