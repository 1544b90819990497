"""Leg geometry: strut angles, strokes and stroke rates from the 3-DOF positions.

Paper section 3.1, eqs (2), (4)-(6).  Coordinates: ``x`` horizontal, outward
from the vehicle axis; ``y`` vertical, up, ground at ``y = 0``.  The main strut
joins the body at ``(l_u, y_c - h_u)``, the auxiliary strut at
``(l_d, y_c - h_d)``; both meet at the footpad ``(x_f, y_f)``.

Reconstruction of eq (2): rake angles measured from the horizontal,
``alpha = atan2(y_c - h_u - y_f, x_f - l_u)``, ``beta = atan2(y_c - h_d - y_f, x_f - l_d)``.
With Table 2's lengths this places both struts' ends at one footpad point with
``alpha = 47.05 deg`` and ``beta = 33.61 deg`` (Table 2: 46.6 and 33.0 deg), which
is the check that the reading is right (``tests/test_physics_geometry.py``).

Eq (4): ``s_p = l_p0 - sqrt((x_f - l_u)^2 + (y_c - h_u - y_f)^2)`` (compression
positive); eq (5) is its time derivative; eq (6) the same for the auxiliary strut.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp


class StrutKinematics(eqx.Module):
    """Angle (rad), stroke (m, shortening positive) and stroke rate (m/s) of one strut."""

    angle_rad: jnp.ndarray
    stroke_m: jnp.ndarray
    velocity_m_s: jnp.ndarray


def strut_kinematics(yc_m, vc_m_s, xf_m, vxf_m_s, yf_m, vyf_m_s, attach_x_m, attach_depth_m, free_length_m):
    """Eqs (2), (4)-(6) for a strut from ``(attach_x, y_c - attach_depth)`` to the footpad."""
    dx = xf_m - attach_x_m
    dy = yc_m - attach_depth_m - yf_m
    length = jnp.sqrt(dx * dx + dy * dy)
    rate = (dx * vxf_m_s + dy * (vc_m_s - vyf_m_s)) / length
    return StrutKinematics(jnp.arctan2(dy, dx), free_length_m - length, -rate)


def footpad_position(hu_m, lu_m, hd_m, ld_m, main_length_m, aux_length_m):
    """Footpad position relative to the body centre, both struts at the given lengths.

    Intersection of the two circles (the outer, lower one). Returns ``(x, y)``
    with ``y`` negative (below the centre of gravity).
    """
    ax, ay = lu_m, -hu_m
    bx, by = ld_m, -hd_m
    d = jnp.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
    a = (main_length_m**2 - aux_length_m**2 + d**2) / (2.0 * d)
    h = jnp.sqrt(main_length_m**2 - a**2)
    ex, ey = (bx - ax) / d, (by - ay) / d
    nx, ny = ey, -ex
    px, py = ax + a * ex + h * nx, ay + a * ey + h * ny
    qx, qy = ax + a * ex - h * nx, ay + a * ey - h * ny
    outer = px > qx
    return jnp.where(outer, px, qx), jnp.where(outer, py, qy)


def truss_ratios(alpha_rad, beta_rad):
    """Static force ratios of the leg as a two-bar truss, ground friction-free.

    Returns ``(F_h / F_n, F_a / F_n)`` (axial forces tension positive, ``F_n`` the
    upward ground force): ``F_h = -F_n / (sin a - cos a tan b)``,
    ``F_a = -F_h cos a / cos b``.  Used to check static equilibrium.
    """
    fh = -1.0 / (jnp.sin(alpha_rad) - jnp.cos(alpha_rad) * jnp.tan(beta_rad))
    return fh, -fh * jnp.cos(alpha_rad) / jnp.cos(beta_rad)
