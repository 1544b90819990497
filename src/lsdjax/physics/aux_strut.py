"""Auxiliary strut: nonlinear spring with viscous damping.

Paper section 3.3, eq (35): ``F_a = K_a |s_a|^e_k sign(s_a) + C_a v_a`` with
``K_a = E_a A_eff / l_a0`` and ``C_a = 2 zeta sqrt(m_d K_a)``.

Here ``s_a`` is the shortening (compression positive) and the returned force is
compression positive; the 3-DOF system converts it to the files' tension-positive
convention.  As in the paper, ``K_a`` is used numerically in ``N/m^e_k``: with
``e_k = 2`` the strut is soft at small deflection and hardens (the paper's
"elastic washers, gaps and freeplay"); 1.4 kN needs 3.6 mm of deflection.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import smooth


def stiffness(elastic_modulus_Pa, effective_area_m2, free_length_m):
    """``K_a = E_a A_eff / l_a0``."""
    return elastic_modulus_Pa * effective_area_m2 / free_length_m


def damping(damping_ratio, lower_mass_kg, stiffness_):
    """``C_a = 2 zeta sqrt(m_d K_a)``."""
    return 2.0 * damping_ratio * jnp.sqrt(lower_mass_kg * stiffness_)


def force_N(stroke_m, velocity_m_s, stiffness_, damping_, exponent, stroke_width_m):
    """Eq (35), compression positive; ``|s|`` and ``sign`` smoothed with ``stroke_width_m``."""
    spring = stiffness_ * smooth.abs_(stroke_m, stroke_width_m) ** (exponent - 1.0) * stroke_m
    return spring + damping_ * velocity_m_s


from ._effect import Effect  # noqa: E402


class AuxStrut(Effect):
    """The auxiliary strut as a nonlinear spring-damper, eq (35)."""

    name = "aux_strut"
    equations = "35"
    ports = ("aux_force_N",)

    def __call__(self, ctx, state, params):
        v = params.vehicle
        k = stiffness(v.aux_elastic_modulus_Pa, v.aux_effective_area_m2, v.aux_strut_length_m)
        c = damping(v.aux_damping_ratio, v.lower_mass_kg, k)
        f = force_N(ctx["aux_stroke_m"], ctx["aux_velocity_m_s"], k, c, v.aux_force_exponent, params.smoothing.strut_width_m)
        return {"aux_force_N": f}, state
