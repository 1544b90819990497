"""Dissolution and release of the entrained air (a candidate missing effect).

Addition (not in the paper).  The paper's air content ``x_a`` (eq 20) is a constant; real
free air dissolves into the oil when the pressure rises and comes back out when it
falls, with a finite rate set by diffusion.  Each chamber ``j`` gets a state ``x_j``, its
free air relative to the nominal content (the oil starts saturated at Patm: ``x_j = 1``),
relaxing to a Henry's-law-like equilibrium::

    dx_j/dt = k (x_eq(P_j) - x_j),     x_eq(P) = Patm / smax(P, Patm)

    smax(P, Patm) = Patm + (P - Patm) sigmoid((P - Patm) / w)      (w = 1 kPa)

``smax`` is a smooth ``max(P, Patm)`` (:func:`lsdjax.physics.smooth.gated_positive`) that is
exactly ``Patm`` at ``P = Patm`` (the rest state is an equilibrium: ``x_eq = 1``) and tends
exponentially to the sharp max on both sides (``x_eq = Patm / P`` to round-off above
``Patm + 40 w``, 1 well below Patm); just below Patm it dips by at most ``0.28 w``, so
``x_eq`` peaks at ``1.0028`` near ``Patm - 1.3 kPa`` (a slight release beyond the nominal
content; real oil saturated at Patm does release air below it, but gaseous cavitation is
otherwise left to the vapour model).  The chamber's air content in eqs (17), (20), (23)-(25) becomes ``x_a x_j``: the
effect adds ``x_j - 1`` to the damper's ``air_content_scale{j}`` input ports.  ``k = 0``
keeps ``x_j = 1`` exactly (the rates are exactly zero), which is the paper's model.

Simplifications, stated honestly:

* ``x_eq = Patm / P`` is phenomenological.  With a Bunsen coefficient of ~0.09 the oil
  could dissolve all of its 0.1 % free air at a few kPa of overpressure; the law here
  dissolves in proportion to the pressure ratio, and the kinetics (one rate ``k`` for
  both directions and both chambers) carry the fit.
* Only the mixture's *properties* follow ``x_j`` (density, bulk modulus, viscosity at the
  current pressure).  The volume change of the free air dissolving at constant pressure,
  ``d/dt [rho (V - V_v)]`` with ``rho`` depending on ``x_j``, is not fed back into the
  pressure rate equation (10); neither is the air carried by the orifice flow from one
  chamber to the other (each chamber's ``x_j`` is local).  Chamber mass (``mass{1,2}_kg``)
  is then not exactly conserved while ``x_j`` changes (the air's mass is 1e-6 of the oil's).

Signature: both test kinds, differently.  Quasi-static (0.2 mm/s, minutes): for ``k``
above ~1 1/s the free air stays at equilibrium, so its volume falls as ``(Patm/P)^2``
instead of ``Patm/P`` (isothermal) and the air knee at the start of compression is
sharper and shorter, loading and unloading alike; for ``k`` below ~1e-3 1/s nothing
changes.  Drops (0.1-0.3 s): the free air dissolves during compression in proportion to
``k`` and the time spent at pressure, so the mixture stiffens: higher pressures and peak
force for the same stroke late in the compression; on rebound the air re-forms late
(stiffer expanding chamber: its pressure falls faster, cavitation earlier or stronger).
Unlike ``air_content``, which acts at once, the drop effect grows with the time at pressure.
Mean damper, 0.04 m drop, ``k = 200 1/s``: up to 50 N (1.5 % of the peak) more
compression force at touchdown, peak force +0.1 %, maximum stroke -0.16 mm.

Note: the reduced quasi-static system (:mod:`lsdjax.systems.quasi_static`) does not
evaluate input-port modifiers (its pressure is algebraic in the nominal air content), so
there this effect currently acts on nothing; its states still integrate, and a large
``k`` makes them stiff (45k explicit steps instead of 361 at ``k = 200 1/s``).
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from . import smooth
from ._effect import Effect, parameter

__all__ = ["AirRelease", "equilibrium_free_air", "free_air_rate_per_s", "PRESSURE_WIDTH_PA"]

PRESSURE_WIDTH_PA = 1.0e3


def equilibrium_free_air(pressure_Pa, atmospheric_pressure_Pa, width_Pa=PRESSURE_WIDTH_PA):
    """Equilibrium free air relative to the nominal content, ``Patm / smax(P, Patm)`` (dimensionless).

    Addition (not in the paper).  Physics: Henry's-law-like dissolution above Patm (module
    docstring); exactly 1 at Patm, ``Patm / P`` well above it, at most 1.0028 just below it
    (``w = 1 kPa``).  Units: pressures Pa.  Signature: with :func:`free_air_rate_per_s`, a stiffer
    mixture after time spent at high pressure (drops).
    """
    excess = smooth.gated_positive(pressure_Pa - atmospheric_pressure_Pa, width_Pa)
    return atmospheric_pressure_Pa / (atmospheric_pressure_Pa + excess)


def free_air_rate_per_s(free_air, pressure_Pa, rate_per_s, atmospheric_pressure_Pa, width_Pa=PRESSURE_WIDTH_PA):
    """``dx/dt = k (x_eq(P) - x)`` (1/s): first-order dissolution / release kinetics.

    Addition (not in the paper).  Physics: diffusion-limited relaxation of the free air to
    :func:`equilibrium_free_air` with one rate ``k`` (1/s) both ways.  Units: ``x``
    dimensionless, ``P`` Pa.  Signature: rate-dependent air content: the pressure peak of a
    drop rises with ``k`` (air dissolved during compression), the rebound pressures fall.
    """
    return rate_per_s * (equilibrium_free_air(pressure_Pa, atmospheric_pressure_Pa, width_Pa) - free_air)


class AirRelease(Effect):
    """Free air of each chamber relaxing at rate ``k`` to ``Patm / max(P, Patm)`` of the nominal content."""

    rate_per_s: jnp.ndarray = parameter(0.0)

    name: ClassVar[str] = "air_release"
    equations: ClassVar[str] = "addition (air content of eqs 17, 20, 23-25)"
    ports: ClassVar[tuple[str, ...]] = ("air_content_scale1", "air_content_scale2")
    state_names: ClassVar[tuple[str, ...]] = ("free_air1", "free_air2")
    state_scales: ClassVar[tuple[float, ...]] = (1.0, 1.0)
    parameters: ClassVar[dict] = {"rate_per_s": (0.0, 200.0, 0.0, "1/s")}
    signature: ClassVar[str] = ("drops: rate-dependent stiffening during compression (higher late-compression pressures "
                                "and peak force for the same stroke), faster pressure fall on rebound.  Physically also a "
                                "sharper, shorter quasi-static air knee once k exceeds ~1 1/s, but lsdjax's reduced "
                                "quasi-static model does not carry it yet")

    def initial_state(self, params, ctx):
        return jnp.ones((2,))

    def modify(self, ctx, state, params):
        return {"air_content_scale1": state[0] - 1.0, "air_content_scale2": state[1] - 1.0}

    def __call__(self, ctx, state, params):
        patm = params.constants.atmospheric_pressure_Pa
        rate = jnp.stack([
            free_air_rate_per_s(state[0], ctx["p1_Pa"], self.rate_per_s, patm),
            free_air_rate_per_s(state[1], ctx["p2_Pa"], self.rate_per_s, patm),
        ])
        return {}, rate
