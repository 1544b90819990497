"""Asymmetric landing: the vehicle tilted at release (a candidate missing effect).

Addition.  The paper's model (and the drop tests' intent) is a level vehicle: all four
footpads touch down together.  A tilt of the vehicle by small angles about its two
horizontal axes puts leg ``k`` (at azimuth ``psi_k = (k - 1) 90 deg``) higher or lower by::

    dh_k = t_x cos(psi_k) + t_y sin(psi_k)          (m; leg 1 at +x, leg 2 at +y, ...)

so each leg's drop height is ``h + dh_k`` and its touchdown is earlier or later.  Modelled,
like the synthetic campaigns, as each leg's quarter-vehicle model falling from its own
height (the tilt's rotational dynamics are not modelled).  ``t_x = t_y = 0`` is the level
landing exactly.

Signature: drops only; touchdown times differ between legs of the same drop (legs 1 and 3,
2 and 4 in opposition); each leg's stroke and force are shifted in time, the body
acceleration (the mean over the legs) is smeared at touchdown.

:func:`tilt_from_touchdowns` inverts the offsets: the tilt that recorded touchdown times imply
(the catalogue's start hint for a diagnosis).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np  # tilt_from_touchdowns reads recorded (host) arrays, never traced ones

from ._effect import parameter


class AsymmetricLanding(eqx.Module):
    """Height differences ``t_x``, ``t_y`` (m) of the tilted vehicle's legs."""

    tilt_x_m: jnp.ndarray = parameter(0.0)
    tilt_y_m: jnp.ndarray = parameter(0.0)

    name: ClassVar[str] = "asymmetric_landing"
    equations: ClassVar[str] = "addition (initial condition)"
    parameters: ClassVar[dict] = {"tilt_x_m": (-0.02, 0.02, 0.0, "m"), "tilt_y_m": (-0.02, 0.02, 0.0, "m")}
    signature: ClassVar[str] = "drops only; touchdown times differ between legs, opposite legs shifted oppositely"

    def height_offsets_m(self, legs) -> jnp.ndarray:
        """Drop height offset of each leg (1-based leg numbers)."""
        psi = (jnp.asarray(legs, dtype=jnp.float64) - 1.0) * (jnp.pi / 2.0)
        return self.tilt_x_m * jnp.cos(psi) + self.tilt_y_m * jnp.sin(psi)


def tilt_from_touchdowns(drops, legs, gravity_m_s2: float, threshold_m: float = 2.0e-4, min_offset_m: float = 2.0e-4):
    """The tilt ``(t_x, t_y)`` (m) that the legs' recorded touchdown times imply, or ``None``.

    Addition (the inverse of :meth:`AsymmetricLanding.height_offsets_m`, a diagnosis's start
    value).  A leg dropped from ``h + dh_k`` touches down ``dh_k / v_td`` later (``v_td = sqrt(2 g
    h)``); each leg's touchdown is taken as its stroke's first rise above ``threshold_m`` (4x the
    stroke noise of the bundled campaigns; the same lag for every leg, so it cancels in the
    differences).  With ``dh_k = t_x cos(psi_k) + t_y sin(psi_k)``, ``t_x = (dh_1 - dh_3) / 2`` and
    ``t_y = (dh_2 - dh_4) / 2``, averaged over the drops.  ``drops``: objects with ``time_s``,
    ``drop_height_m`` and ``stroke_m`` (leg -> array), as :class:`lsdjax.data.DropTest`.  ``None``
    without all four legs in every drop, a leg whose stroke never rises, or when both implied
    offsets stay within ``min_offset_m`` (nothing to start from).
    """
    if sorted(legs) != [1, 2, 3, 4]:
        return None
    tx, ty = [], []
    for t in drops:
        if not all(k in t.stroke_m for k in legs):
            return None
        v_td = float(np.sqrt(2.0 * gravity_m_s2 * t.drop_height_m))
        times = {}
        for k in legs:
            above = np.flatnonzero(np.asarray(t.stroke_m[k]) > threshold_m)
            if not len(above):
                return None
            times[k] = float(t.time_s[above[0]])
        dh = {k: v_td * (times[k] - np.mean(list(times.values()))) for k in legs}
        tx.append(0.5 * (dh[1] - dh[3]))
        ty.append(0.5 * (dh[2] - dh[4]))
    if not tx:
        return None
    x, y = float(np.mean(tx)), float(np.mean(ty))
    if max(abs(x), abs(y)) < min_offset_m:
        return None
    return x, y
