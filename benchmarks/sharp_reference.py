"""Sharp-switch reference model: plain numpy/scipy, event restarts, as the paper did.

The paper (section 3.5) integrated its model with MATLAB's ``ode45`` and the
``events`` option, restarting the solver at every switch of the hybrid model.
This module does the same with :func:`scipy.integrate.solve_ivp` (``RK45``,
the same Dormand-Prince 5(4) pair as ``ode45``) for the *same equations* as
:mod:`lsdjax`, but with every switch sharp:

* cavitation (per chamber ``j``): non-cavitating ``dP_j = r_j B_j / V_j``,
  ``V_v,j = 0`` (eq 10); cavitating ``dP_j = 0``, ``dV_v,j = -r_j`` (eq 15), with
  ``r_j = (mass inflow)/rho_j - dV_j/dt``.  Events: ``P_j = P_v`` falling ->
  cavitating; ``V_v,j = 0`` falling -> non-cavitating.
* reset-integral friction (eqs 31-34 seal, 33 + 37 ground): stick
  ``ds/dt = v``, ``F = K (1 + a_r) s + C_r v``; slip ``ds/dt = 0``,
  ``F = K (1 + a_r exp(-|v|/b)) s_r0 sign(s)``.  Events: ``|s| = s_r0`` rising
  -> slip; ``v sign(s) = 0`` falling -> stick.
* ground contact (eq 36): ``F_n = 0`` in the air, else
  ``max(K_g d^e_n + C_gmax min(d/pen, 1) dd/dt, 0)``.  Modes air / ramp / full
  (events at ``d = 0`` and ``d = pen``) and the clamp (event at raw force 0).
* ``Q|Q|`` (orifice) and ``|s|^(e_k-1) s`` (aux strut) are C1: no events.
* end stops are left out; :func:`drop_sharp` asserts the stroke stays inside
  ``[-1e-4 m, V01/A_P1]``, where they would carry nothing.

Nothing here imports jax: a :class:`lsdjax.Parameters` (or anything with the
same attribute tree) is read once into Python floats by :func:`constants_of`.

Restarts.  Every mode change is a terminal event with a direction; the solver is
restarted at the event time in the new mode, with the switched state snapped to
its boundary value (``P_j = P_v`` and ``V_v,j = 0`` at cavitation onset,
``V_v,j = 0`` at collapse, ``s = +-s_r0`` at slip onset, ``s`` nudged 1e-12
relative inside the threshold at re-stick).  Each new mode is consistent with
the direction in which the state leaves the boundary, so the event that fired
sits at ``g = 0`` moving *away* from its trigger direction and cannot refire;
the guard in :func:`_integrate_hybrid` raises if more than 50 events pile up
within 1e-12 s (a Zeno loop would show up there, none occurs).

Scaling and tolerances.  ``solve_ivp`` gets a per-component absolute tolerance
``atol * scale`` with the same characteristic magnitudes lsdjax uses for its
error norm: 1 for the mechanical states (m, m/s), 1 MPa for pressures,
1 cm^3 for vapour volumes, 1e-4 m^3/s for the orifice flow, 0.1 mm for the
friction states.  The default ``rtol = 1e-8``, ``atol = 1e-10`` (scaled) is two
orders tighter than lsdjax's defaults (1e-6 / 1e-8), so in comparisons the
reference's own integration error is negligible.  ``max_step = 1e-3 s`` keeps
an RK45 step from jumping over a short excursion of an event function (a
double zero crossing inside one step would go unnoticed).

The drop is non-stiff enough for RK45 (fastest hydraulic mode about
1.2e4 rad/s, the orifice inertance against chamber 2's compliance); LSODA can
be chosen with ``method="LSODA"``.
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

# state layout (same meaning and order as lsdjax.Landing: mech, hyd, seal, ground)
YC, VC, XF, VXF, YF, VYF, P1, P2, VV1, VV2, Q, SR, SRF = range(13)
STATE_NAMES = ("yc_m", "vc_m_s", "xf_m", "vxf_m_s", "yf_m", "vyf_m_s", "p1_Pa", "p2_Pa",
               "vapor1_m3", "vapor2_m3", "flow_m3_s", "friction_state_m", "ground_friction_state_m")
STATE_SCALE = np.array([1.0] * 6 + [1.0e6, 1.0e6, 1.0e-6, 1.0e-6, 1.0e-4, 1.0e-4, 1.0e-4])

QS_SPEED_M_S = 2.0e-4
QS_AMPLITUDE_M = 0.038
QS_CYCLES = 2

_EV_GUARD = 50  # events allowed within 1e-12 s of each other before we call it a Zeno loop


# ----------------------------------------------------------------------------- parameters


def constants_of(params) -> SimpleNamespace:
    """Every leaf of ``params.damper``, ``.constants``, ``.vehicle`` as a Python float, plus derived constants.

    ``params.smoothing`` is ignored: this model has no smoothing widths.
    """
    k = {}
    for table in ("damper", "constants", "vehicle"):
        sub = getattr(params, table)
        names = [f.name for f in dataclasses.fields(sub)] if dataclasses.is_dataclass(sub) else list(vars(sub))
        for name in names:
            k[name] = float(getattr(sub, name))
    c = SimpleNamespace(**k)
    c.A1 = math.pi * c.cylinder_diameter_m**2 / 4.0
    c.A2 = math.pi * (c.cylinder_diameter_m**2 - c.rod_diameter_m**2) / 4.0
    c.max_stroke_m = c.lower_chamber_volume_m3 / c.A1
    c.air_ratio = c.air_content / (1.0 - c.air_content)  # V_air(Patm) per unit liquid volume
    c.fluid_mass = c.liquid_density_kg_m3 + c.air_density_kg_m3 * c.air_ratio  # eq 17
    c.laminar = 8.0 * math.pi * c.orifice_length_m * c.orifice_count / c.orifice_area_m2**2  # times mu
    c.turbulent = 1.0 / (2.0 * (c.discharge_coefficient * c.orifice_area_m2) ** 2)  # times rho
    c.inertance_per_rho = c.orifice_length_m / (c.contraction_coefficient * c.orifice_area_m2)
    c.Ka = c.aux_elastic_modulus_Pa * c.aux_effective_area_m2 / c.aux_strut_length_m
    c.Ca = 2.0 * c.aux_damping_ratio * math.sqrt(c.lower_mass_kg * c.Ka)
    return c


# ----------------------------------------------------------------------------- fluid (eqs 16-25, 30)


def _fluid(P, c, n, vapor_m3=0.0, volume_m3=1.0):
    """``(rho, B, mu)`` of the air-liquid mixture at ``P``; the vapour enters only mu (eq 30).

    ``P`` is floored at 1 Pa only so that an RK45 trial stage that overshoots
    far below the vapour pressure stays finite (the step is then rejected);
    accepted states never go below ``P_v`` (the cavitation event holds them there).
    """
    P = max(P, 1.0)
    b_liq = c.bulk_modulus_slope * (P - c.atmospheric_pressure_Pa) + c.liquid_bulk_modulus_Pa  # eq 21
    v_liq = (c.liquid_bulk_modulus_Pa / b_liq) ** (1.0 / c.bulk_modulus_slope)  # eqs 19, 22
    v_air = c.air_ratio * (c.atmospheric_pressure_Pa / P) ** (1.0 / n)  # eq 20
    v_tot = v_liq + v_air
    rho = c.fluid_mass / v_tot  # eq 23
    bulk = v_tot / (v_liq / b_liq + v_air / (n * P))  # eq 24 (tangent modulus of eq 23)
    gas = v_air
    if vapor_m3 > 0.0:
        gas += vapor_m3 / max(volume_m3 - vapor_m3, 1e-12) * v_tot
    mu = c.liquid_viscosity_Pa_s * (1.0 + c.viscosity_air_coefficient * gas / (gas + v_liq))  # eqs 25, 30
    return rho, bulk, mu


def _sign(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


# ----------------------------------------------------------------------------- hybrid integration driver


def _integrate_hybrid(rhs, events_of, transition, y0, mode0, t0, t1, *, method, rtol, atol, max_step):
    """Integrate a hybrid system with terminal directional events and restarts.

    ``events_of(mode)`` returns a list of ``(event_fn, direction, label)``;
    ``transition(mode, labels, t, y)`` returns the new ``(mode, y)``.
    Returns the list of segments ``(ta, tb, OdeSolution, mode)`` and statistics.
    """
    segments, log = [], []
    t, y, mode = t0, np.array(y0, dtype=float), mode0
    nfev = njev = nsteps = 0
    pile = 0
    while t < t1:
        evs = events_of(mode)
        fns = []
        for fn, direction, _ in evs:
            fn.terminal, fn.direction = True, direction
            fns.append(fn)
        sol = solve_ivp(lambda tt, yy: rhs(tt, yy, mode), (t, t1), y, method=method, rtol=rtol, atol=atol,
                        events=fns or None, dense_output=True, max_step=max_step)
        if sol.status < 0:
            raise RuntimeError(f"solve_ivp failed at t={sol.t[-1]:.6g} in mode {mode}: {sol.message}")
        nfev += sol.nfev
        njev += sol.njev
        nsteps += len(sol.t) - 1
        tb = float(sol.t[-1])
        segments.append((t, tb, sol.sol, mode))
        if sol.status == 0:
            break
        fired = [evs[i][2] for i in range(len(evs)) if len(sol.t_events[i]) and abs(sol.t_events[i][-1] - tb) <= 1e-15 * max(1.0, abs(tb))]
        y_ev = sol.y[:, -1].copy()
        new_mode, y_new = transition(mode, fired, tb, y_ev)
        log.append((tb, tuple(fired), mode, new_mode))
        pile = pile + 1 if tb - t < 1e-12 else 0
        if pile > _EV_GUARD:
            raise RuntimeError(f"event pile-up (Zeno loop?) at t={tb:.12g}: last events {log[-5:]}")
        t, y, mode = tb, y_new, new_mode
    return segments, {"rhs_evaluations": nfev, "jacobian_evaluations": njev, "steps": nsteps, "events": len(log),
                      "restarts": len(log), "event_log": log}


def _sample(segments, ts, fn):
    """Evaluate ``fn(t, y, mode)`` at each ``t`` in ``ts`` from the segments' dense outputs.

    A time exactly at a switch is taken from the segment that starts there.
    """
    ts = np.asarray(ts, dtype=float)
    rows = [None] * len(ts)
    starts = np.array([s[0] for s in segments])
    for i, t in enumerate(ts):
        k = int(np.searchsorted(starts, t, side="right") - 1)
        k = min(max(k, 0), len(segments) - 1)
        ta, tb, dense, mode = segments[k]
        y = dense(min(max(t, ta), tb))
        rows[i] = fn(t, y, mode)
    return rows


# ----------------------------------------------------------------------------- 3-DOF drop

# mode tuple: (cav1, cav2, seal, ground, contact, clamp)
#   cav_j: bool; seal/ground: 0 stick or +-1 slip direction; contact: 0 air, 1 ramp, 2 full; clamp: bool


def initial_drop_state(c, drop_height_m):
    """Same initial state as ``lsdjax.Landing.initial_state``: at rest, strut unloaded, footpad at ``h``."""
    # footpad: intersection of the two strut circles about their body joints (outer, lower point)
    ax, ay = c.main_attach_offset_m, -c.main_attach_depth_m
    bx, by = c.aux_attach_offset_m, -c.aux_attach_depth_m
    d = math.hypot(bx - ax, by - ay)
    a = (c.main_strut_length_m**2 - c.aux_strut_length_m**2 + d**2) / (2.0 * d)
    h = math.sqrt(c.main_strut_length_m**2 - a**2)
    ex, ey = (bx - ax) / d, (by - ay) / d
    cand = [(ax + a * ex + s * h * ey, ay + a * ey - s * h * ex) for s in (1.0, -1.0)]
    xf, yf_rel = max(cand)  # the outer one
    y0 = np.zeros(13)
    y0[YC], y0[XF], y0[YF] = drop_height_m - yf_rel, xf, drop_height_m
    y0[P1] = y0[P2] = c.atmospheric_pressure_Pa
    return y0


def _strut(y, attach_x, attach_depth, free_length):
    dx = y[XF] - attach_x
    dy = y[YC] - attach_depth - y[YF]
    length = math.sqrt(dx * dx + dy * dy)
    rate = (dx * y[VXF] + dy * (y[VC] - y[VYF])) / length
    return dy / length, dx / length, free_length - length, -rate  # sin, cos, stroke, stroke rate


def _ground_raw(c, y, contact):
    """Eq 36 before the clamp; ``contact`` 1 = ramp (d < pen), 2 = full."""
    depth = max(-y[YF], 0.0)
    ramp = depth / c.ground_ramp_depth_m if contact == 1 else 1.0
    return c.ground_stiffness_N_m * depth**c.ground_exponent + c.ground_max_damping_N_s_m * ramp * (-y[VYF])


def _friction(K, s, v, mode, s0, a_r, C_r, b):
    """Reset-integral friction (eq 33): ``(ds/dt, F)`` for mode 0 (stick) or +-1 (slip)."""
    if mode == 0:
        return v, K * (1.0 + a_r) * s + C_r * v
    return 0.0, K * (1.0 + a_r * math.exp(-abs(v) / b)) * s0 * mode


def _drop_rhs(c, t, y, mode, want=False):
    cav1, cav2, seal, ground, contact, clamp = mode
    n = c.polytropic_exponent_dynamic
    patm = c.atmospheric_pressure_Pa
    sa, ca, s_p, v_p = _strut(y, c.main_attach_offset_m, c.main_attach_depth_m, c.main_strut_length_m)
    sb, cb, s_a, v_a = _strut(y, c.aux_attach_offset_m, c.aux_attach_depth_m, c.aux_strut_length_m)
    # chambers (eq 9)
    v1, v2 = c.lower_chamber_volume_m3 - c.A1 * s_p, c.upper_chamber_volume_m3 + c.A2 * s_p
    dv1, dv2 = -c.A1 * v_p, c.A2 * v_p
    p1, p2, vv1, vv2, q = y[P1], y[P2], y[VV1], y[VV2], y[Q]
    rho1, b1, mu1 = _fluid(p1, c, n, vv1, v1)
    rho2, b2, mu2 = _fluid(p2, c, n, vv2, v2)
    rho, mu = 0.5 * (rho1 + rho2), 0.5 * (mu1 + mu2)
    # orifice (eqs 11-13)
    loss = c.laminar * mu * q + c.turbulent * rho * q * abs(q)
    dq = (p1 - p2 - loss) / (rho * c.inertance_per_rho)
    # pressures / vapour (eqs 10, 15)
    r1 = -rho * q / rho1 - dv1
    r2 = rho * q / rho2 - dv2
    dp1, dvv1 = (0.0, -r1) if cav1 else (r1 * b1 / v1, 0.0)
    dp2, dvv2 = (0.0, -r2) if cav2 else (r2 * b2 / v2, 0.0)
    # seal friction (eqs 31-34)
    k_seal = c.friction_rate_N_m + c.friction_rate_slope_N_m_Pa * (p1 - patm)
    dsr, f_seal = _friction(k_seal, y[SR], v_p, seal, c.friction_threshold_m, c.friction_stick_increase,
                            c.stick_damping_N_s_m, c.stribeck_velocity_m_s)
    f_damper = c.A1 * (p1 - patm) - c.A2 * (p2 - patm) + f_seal  # compression positive, gauge pressures
    # aux strut (eq 35)
    f_aux = c.Ka * abs(s_a) ** (c.aux_force_exponent - 1.0) * s_a + c.Ca * v_a
    # ground (eqs 36, 37, 33)
    if contact == 0 or clamp:
        fn = 0.0
    else:
        fn = max(_ground_raw(c, y, contact), 0.0)
    k_g = c.ground_friction_coefficient * fn / c.ground_friction_threshold_m
    dsrf, f_gf = _friction(k_g, y[SRF], y[VXF], ground, c.ground_friction_threshold_m, c.friction_stick_increase,
                           c.ground_stick_damping_N_s_m if fn > 0.0 else 0.0, c.stribeck_velocity_m_s)
    ft = -f_gf
    # equations of motion (eqs 1, 3): tensions T = -F
    th, ta = -f_damper, -f_aux
    g = c.gravity_m_s2
    ac = (-th * sa - ta * sb) / c.upper_mass_kg - g
    axf = (-th * ca - ta * cb + ft) / c.lower_mass_kg
    ayf = (th * sa + ta * sb + fn) / c.lower_mass_kg - g
    dy = np.array([y[VC], ac, y[VXF], axf, y[VYF], ayf, dp1, dp2, dvv1, dvv2, dq, dsr, dsrf])
    if not want:
        return dy
    return dy, {
        "stroke_m": s_p, "velocity_m_s": v_p, "main_force_N": th, "aux_force_N": ta, "aux_stroke_m": s_a,
        "accel_m_s2": ac, "ground_normal_N": fn, "ground_tangential_N": ft, "p1_Pa": p1, "p2_Pa": p2,
        "vapor1_m3": vv1, "vapor2_m3": vv2, "flow_m3_s": q, "damper_force_N": f_damper, "friction_force_N": f_seal,
        "yc_m": y[YC], "xf_m": y[XF], "yf_m": y[YF], "vc_m_s": y[VC],
    }


def _drop_events(c, mode):
    cav1, cav2, seal, ground, contact, clamp = mode
    pv = c.vapor_pressure_Pa
    ev = []
    ev.append((lambda t, y: y[VV1], -1, "collapse1") if cav1 else (lambda t, y: y[P1] - pv, -1, "cavitate1"))
    ev.append((lambda t, y: y[VV2], -1, "collapse2") if cav2 else (lambda t, y: y[P2] - pv, -1, "cavitate2"))

    def v_p(y):
        return _strut(y, c.main_attach_offset_m, c.main_attach_depth_m, c.main_strut_length_m)[3]

    s0, s0g = c.friction_threshold_m, c.ground_friction_threshold_m
    if seal == 0:
        ev.append((lambda t, y: abs(y[SR]) - s0, 1, "seal_slip"))
    else:
        ev.append((lambda t, y: seal * v_p(y), -1, "seal_stick"))
    if ground == 0:
        ev.append((lambda t, y: abs(y[SRF]) - s0g, 1, "ground_slip"))
    else:
        ev.append((lambda t, y: ground * y[VXF], -1, "ground_stick"))
    pen = c.ground_ramp_depth_m
    if contact == 0:
        ev.append((lambda t, y: -y[YF], 1, "touch"))
    else:
        ev.append((lambda t, y: -y[YF] - pen, 1 if contact == 1 else -1, "full" if contact == 1 else "ramp"))
        if contact == 1:
            ev.append((lambda t, y: -y[YF], -1, "lift"))
        if clamp:
            ev.append((lambda t, y: _ground_raw(c, y, contact), 1, "unclamp"))
        else:
            ev.append((lambda t, y: _ground_raw(c, y, contact), -1, "clamp"))
    return ev


def _drop_transition(c, mode, fired, t, y):
    cav1, cav2, seal, ground, contact, clamp = mode
    y = y.copy()
    for lab in fired:
        if lab == "cavitate1":
            cav1, y[P1], y[VV1] = True, c.vapor_pressure_Pa, 0.0
        elif lab == "cavitate2":
            cav2, y[P2], y[VV2] = True, c.vapor_pressure_Pa, 0.0
        elif lab == "collapse1":
            cav1, y[VV1] = False, 0.0
        elif lab == "collapse2":
            cav2, y[VV2] = False, 0.0
        elif lab == "seal_slip":
            seal = int(_sign(y[SR]))
            y[SR] = seal * c.friction_threshold_m
        elif lab == "seal_stick":
            y[SR] = seal * c.friction_threshold_m * (1.0 - 1e-12)
            seal = 0
        elif lab == "ground_slip":
            ground = int(_sign(y[SRF]))
            y[SRF] = ground * c.ground_friction_threshold_m
        elif lab == "ground_stick":
            y[SRF] = ground * c.ground_friction_threshold_m * (1.0 - 1e-12)
            ground = 0
        elif lab == "touch":
            contact, clamp, y[YF] = 1, False, 0.0
        elif lab == "lift":
            contact, clamp, y[YF] = 0, False, 0.0
        elif lab == "full":
            contact = 2
        elif lab == "ramp":
            contact = 1
        elif lab == "clamp":
            clamp = True
        elif lab == "unclamp":
            clamp = False
        else:  # pragma: no cover
            raise ValueError(lab)
    return (cav1, cav2, seal, ground, contact, clamp), y


DROP_CHANNELS = ("stroke_m", "velocity_m_s", "main_force_N", "aux_force_N", "aux_stroke_m", "accel_m_s2",
                 "ground_normal_N", "ground_tangential_N", "p1_Pa", "p2_Pa", "vapor1_m3", "vapor2_m3", "flow_m3_s",
                 "damper_force_N", "friction_force_N", "yc_m", "xf_m", "yf_m", "vc_m_s")


def drop_sharp(params, drop_height_m, ts, rtol=1e-8, atol=1e-10, method="RK45", max_step=1e-3, t0=0.0, t1=None):
    """Sharp-switch 3-DOF drop: vehicle released at rest, footpad ``drop_height_m`` above the ground.

    ``ts``: save times (s). ``atol`` is per scaled state (see module docstring:
    the absolute tolerance of state ``i`` is ``atol * STATE_SCALE[i]``).
    Returns a dict of numpy arrays (``t`` and :data:`DROP_CHANNELS`; forces
    ``main_force_N``/``aux_force_N`` tension positive, ``damper_force_N``
    compression positive) plus the integration statistics ``rhs_evaluations``,
    ``steps``, ``events``, ``restarts``, ``event_log`` (time, events, old and new mode),
    ``event_counts`` (per event label) and ``wall_s``.
    """
    import time

    c = constants_of(params)
    ts = np.asarray(ts, dtype=float)
    t1 = float(ts[-1]) if t1 is None else float(t1)
    y0 = initial_drop_state(c, float(drop_height_m))
    mode0 = (False, False, 0, 0, 0, False)
    start = time.perf_counter()
    segments, stats = _integrate_hybrid(
        lambda t, y, m: _drop_rhs(c, t, y, m), lambda m: _drop_events(c, m), lambda m, f, t, y: _drop_transition(c, m, f, t, y),
        y0, mode0, float(t0), t1, method=method, rtol=rtol, atol=atol * STATE_SCALE, max_step=max_step,
    )
    wall = time.perf_counter() - start
    rows = _sample(segments, ts, lambda t, y, m: _drop_rhs(c, t, y, m, want=True)[1])
    out = {k: np.array([r[k] for r in rows]) for k in DROP_CHANNELS}
    out["t"] = ts
    # end stops are omitted: check the stroke stays where they would carry nothing
    smin, smax = float(out["stroke_m"].min()), float(out["stroke_m"].max())
    assert smin >= -1e-4 and smax <= c.max_stroke_m, f"stroke left [0, {c.max_stroke_m:.4g}] m: [{smin:.3g}, {smax:.3g}]"
    counts = {}
    for _, labels, _, _ in stats["event_log"]:
        for lab in labels:
            counts[lab] = counts.get(lab, 0) + 1
    out.update(stats, event_counts=counts, wall_s=wall)
    return out


# ----------------------------------------------------------------------------- quasi-static test


def qs_pressure_sharp(stroke_m, c, n=None):
    """Common chamber pressure at a quasi-static stroke: mass conservation solved with brentq.

    ``V01 + V02 - A_rod s = (V01 + V02)(1 - x_a) (V_liq(P) + V_air(P))`` (eqs 9, 19-20).
    """
    n = c.polytropic_exponent_quasi_static if n is None else n
    total = c.lower_chamber_volume_m3 + c.upper_chamber_volume_m3
    target = (total - (c.A1 - c.A2) * stroke_m) / (total * (1.0 - c.air_content))
    patm = c.atmospheric_pressure_Pa

    def g(P):
        b = c.bulk_modulus_slope * (P - patm) + c.liquid_bulk_modulus_Pa
        return (c.liquid_bulk_modulus_Pa / b) ** (1.0 / c.bulk_modulus_slope) + c.air_ratio * (patm / P) ** (1.0 / n) - target

    return brentq(g, 1.0, 1.0e10, xtol=1e-9, rtol=1e-15, maxiter=200)


def qs_stroke(t, speed=QS_SPEED_M_S, amplitude=QS_AMPLITUDE_M):
    """Machine triangle wave ``0 -> amplitude -> 0``; at a reversal the velocity of the leg that starts there."""
    half = amplitude / speed
    phase = np.mod(t, 2.0 * half)
    up = phase < half
    return np.where(up, speed * phase, speed * (2.0 * half - phase)), np.where(up, speed, -speed)


def quasi_static_sharp(params, ts, rtol=1e-10, atol=1e-14, method="RK45", cycles=QS_CYCLES,
                       speed_m_s=QS_SPEED_M_S, amplitude_m=QS_AMPLITUDE_M):
    """Sharp quasi-static test 0 -> 38 mm -> 0 at 0.2 mm/s (``cycles`` cycles), same reduced form as lsdjax.

    The seal-friction state is the only ODE (stick ``ds/dt = v``, slip 0, event
    ``|s| = s_r0``); the machine reversals (every ``amplitude/speed`` s) are
    restarts, where a slipping seal whose velocity reverses re-sticks.  The
    pressure is algebraic (:func:`qs_pressure_sharp`, isothermal ``n = 1.0``).
    Returns ``t``, ``stroke_m``, ``velocity_m_s``, ``p1_Pa``, ``friction_force_N``,
    ``force_N`` (damper force, compression positive, = lsdjax's ``damper_force_N``)
    and the statistics.
    """
    import time

    c = constants_of(params)
    ts = np.asarray(ts, dtype=float)
    half = amplitude_m / speed_m_s
    t_end = 2.0 * half * cycles
    s0 = c.friction_threshold_m
    start = time.perf_counter()
    segs = []
    nfev = nsteps = 0
    log = []
    y, mode = np.zeros(1), 0  # friction state, 0 stick / +-1 slip
    for k in range(2 * cycles):
        ta, tb = k * half, (k + 1) * half
        v = speed_m_s if k % 2 == 0 else -speed_m_s
        if mode != 0 and mode * v < 0:  # reversal: the slipping seal sticks again
            log.append((ta, ("reversal_stick",), mode, 0))
            y = np.array([mode * s0 * (1.0 - 1e-12)])
            mode = 0
        t = ta
        while t < tb:
            if mode == 0:
                ev = lambda t, y: abs(y[0]) - s0  # noqa: E731
                ev.terminal, ev.direction = True, 1
                evs = [ev]
            else:
                evs = None
            m = mode
            sol = solve_ivp(lambda t, y: [v if m == 0 else 0.0], (t, tb), y, method=method, rtol=rtol, atol=atol,
                            events=evs, dense_output=True)
            nfev += sol.nfev
            nsteps += len(sol.t) - 1
            segs.append((t, float(sol.t[-1]), sol.sol, mode, v))
            y = sol.y[:, -1].copy()
            if sol.status == 1:
                mode = int(_sign(y[0]))
                y[0] = mode * s0
                log.append((float(sol.t[-1]), ("seal_slip",), 0, mode))
            t = float(sol.t[-1])
    wall_ode = time.perf_counter() - start
    # final reversal at t_end (the triangle continues upward there, as lsdjax's triangle_stroke)
    v_end = speed_m_s
    if mode != 0 and mode * v_end < 0:
        y, mode = np.array([mode * s0 * (1.0 - 1e-12)]), 0
    final = (y.copy(), mode)

    starts = np.array([s[0] for s in segs])
    rows = []
    for t in ts:
        stroke, vel = (float(a) for a in qs_stroke(t, speed_m_s, amplitude_m))
        if t >= t_end:
            sr, m = final[0][0], final[1]
        else:
            k = int(np.searchsorted(starts, t, side="right") - 1)
            ta, tb, dense, m, _ = segs[k]
            sr = float(dense(min(max(t, ta), tb))[0])
        p = qs_pressure_sharp(stroke, c)
        kr = c.friction_rate_N_m + c.friction_rate_slope_N_m_Pa * (p - c.atmospheric_pressure_Pa)
        _, f = _friction(kr, sr, vel, m, s0, c.friction_stick_increase, c.stick_damping_N_s_m, c.stribeck_velocity_m_s)
        pf = (c.A1 - c.A2) * (p - c.atmospheric_pressure_Pa)
        rows.append((stroke, vel, p, f, pf + f, sr))
    arr = np.array(rows)
    wall = time.perf_counter() - start
    return {
        "t": ts, "stroke_m": arr[:, 0], "velocity_m_s": arr[:, 1], "p1_Pa": arr[:, 2], "friction_force_N": arr[:, 3],
        "force_N": arr[:, 4], "friction_state_m": arr[:, 5], "rhs_evaluations": nfev, "steps": nsteps,
        "events": len(log), "restarts": len(segs) - 1, "event_log": log, "wall_s": wall, "wall_ode_s": wall_ode,
    }


def rrms(a, b):
    """Relative RMS difference ``sqrt(sum (a-b)^2 / sum b^2)`` (``b`` the reference)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.sqrt(np.sum((a - b) ** 2) / np.sum(b**2)))
