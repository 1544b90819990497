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
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp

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
