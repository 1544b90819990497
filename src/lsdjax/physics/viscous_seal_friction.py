"""Viscous drag of lubricated seals (a candidate missing effect).

Addition (not in the paper).  The paper's seal friction (eqs 31-34,
:mod:`lsdjax.physics.seal_friction`) is a stick-slip (Coulomb-like) law whose slip level
does not grow with speed.  A seal riding on an oil film (hydrodynamic lubrication) adds
a drag proportional to the sliding speed::

    F_v = c_v v        (N; compression positive, like the other damper force effects)

with ``v`` the damper's stroke rate (m/s) and ``c_v`` (N s/m) the film's shear
resistance (roughly ``mu_film * contact area / film thickness``).  It is added to the
``damper_force_N`` and ``friction_force_N`` ports, on top of the paper's friction (use
``DamperModel.without("seal_friction")`` to replace it instead).  ``c_v = 0`` adds exactly
zero (the paper's model).  It has no state and no feedback on the hydraulics: with a
prescribed stroke (the local damper model) the force changes by exactly ``c_v v``.

Signature: proportional to the stroke velocity, so invisible in the 0.2 mm/s
quasi-static test (``c_v v < 0.4 N`` at the 2000 N s/m bound, against the paper's seal
friction of ~200 N, ``K_r s_r0`` at Patm), and in phase with the velocity in the drops:
largest at touchdown (the highest stroke rate) and again, with the opposite sign, during
rebound; zero at the maximum stroke, which is smaller, so the (spring-dominated) peak
force falls.  Mean damper, 0.04 m drop, ``c_v = 1000 N s/m``: 270 N more compression force
at touchdown, peak force -5 %, maximum stroke -0.75 mm, rebound -1.7 mm.  A friction level
that grows with speed distinguishes it from the paper's friction, whose slip force is
flat with speed (falling slightly, Stribeck).
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from ._effect import Effect, parameter

__all__ = ["ViscousSealFriction", "force_N"]


def force_N(velocity_m_s, viscous_coefficient_N_s_m):
    """Viscous seal drag ``F = c_v v`` (N, compression positive).

    Addition (not in the paper).  Physics: shear of the lubricating film under the seals.
    Units: ``v`` m/s, ``c_v`` N s/m.  Signature: a force in phase with the stroke velocity,
    at touchdown and rebound in drops, invisible in the quasi-static test.
    """
    return viscous_coefficient_N_s_m * velocity_m_s


class ViscousSealFriction(Effect):
    """Lubricated-seal viscous drag ``c_v v`` (in addition to the paper's seal friction)."""

    viscous_coefficient_N_s_m: jnp.ndarray = parameter(0.0)

    name: ClassVar[str] = "viscous_seal_friction"
    equations: ClassVar[str] = "addition"
    ports: ClassVar[tuple[str, ...]] = ("damper_force_N", "friction_force_N")
    parameters: ClassVar[dict] = {"viscous_coefficient_N_s_m": (0.0, 2000.0, 0.0, "N s/m")}
    signature: ClassVar[str] = ("drops: a force in phase with the stroke velocity (touchdown, rebound), zero at maximum "
                                "stroke; invisible in the 0.2 mm/s quasi-static test (c_v v < 0.4 N)")

    def __call__(self, ctx, state, params):
        f = force_N(ctx["velocity_m_s"], self.viscous_coefficient_N_s_m)
        return {"damper_force_N": f, "friction_force_N": f}, jnp.zeros_like(state)
