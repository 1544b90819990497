"""The 3-DOF drop: free fall, static equilibrium, conservation, dissipation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lsdjax as L
from lsdjax.physics import AuxStrut, GroundContact, geometry


@pytest.mark.parametrize("cond,h", [(1, 0.04), (2, 0.10)])
def test_free_fall_touchdown_time(drops, cond, h, mean_params):
    """Touchdown (first footpad penetration) at sqrt(2h/g) within 0.2 ms; free-fall accel = -g."""
    o = drops[cond]
    t, yf = o["t"], o["yf_m"]
    i = int(np.argmax(yf < 0.0))
    # linear interpolation of the zero crossing between saved samples
    t_td = t[i - 1] + (t[i] - t[i - 1]) * yf[i - 1] / (yf[i - 1] - yf[i])
    assert abs(t_td - np.sqrt(2 * h / 9.81)) < 2e-4
    before = t < t_td - 2e-3
    np.testing.assert_allclose(o["accel_m_s2"][before], -9.81, atol=1e-3)  # solver-level ringing ~2e-5
    assert np.max(np.abs(o["main_force_N"][before])) < 1.0


def test_static_equilibrium_matches_truss_ratios(mean_params):
    """At rest (ground friction off, so the leg is a two-bar truss): strut forces / ground force.

    Statics do not depend on damping, so the stick damping is raised to let the
    vehicle settle within 3 s (with the Table 4 value the bounce on the liquid
    spring, its seal stuck, decays over many seconds).
    """
    system = L.Landing(effects=(AuxStrut(), GroundContact()))
    ts = jnp.linspace(2.5, 3.0, 11)
    p = mean_params.replace(stick_damping_N_s_m=3e4)
    cfg = L.SolverConfig(max_steps=100_000)
    sol = L.check(jax.jit(lambda p: L.solve(system, p, system.initial_state(p, 0.005), 0.0, 3.0, ts, cfg))(p), "settle")
    o = {k: np.asarray(v)[-1] for k, v in sol.outputs.items() if k != "state"}
    v = mean_params.vehicle
    weight = float((v.upper_mass_kg + v.lower_mass_kg) * v.gravity_m_s2)
    assert abs(float(np.asarray(sol.outputs["vc_m_s"])[-1])) < 1e-6  # at rest
    assert o["ground_normal_N"] == pytest.approx(weight, rel=1e-5)
    fh, fa = geometry.truss_ratios(o["main_angle_rad"], o["aux_angle_rad"])
    # the lower mass's own weight is carried by the ground directly: the struts carry m_u g
    mu_share = float(v.upper_mass_kg / (v.upper_mass_kg + v.lower_mass_kg))
    assert o["main_force_N"] / o["ground_normal_N"] == pytest.approx(float(fh) * mu_share, rel=1e-4)
    assert o["aux_force_N"] / o["ground_normal_N"] == pytest.approx(float(fa) * mu_share, rel=1e-4)
    # with Table 2's rake angles the ratios are -3.57 and +2.92
    fh2, fa2 = geometry.truss_ratios(np.radians(46.6), np.radians(33.0))
    assert float(fh2) == pytest.approx(-3.567, abs=2e-3) and float(fa2) == pytest.approx(2.922, abs=2e-3)


def test_footpad_geometry_reproduces_table2_rake_angles(mean_params):
    v = mean_params.vehicle
    x, y = geometry.footpad_position(v.main_attach_depth_m, v.main_attach_offset_m, v.aux_attach_depth_m, v.aux_attach_offset_m,
                                     v.main_strut_length_m, v.aux_strut_length_m)
    k = geometry.strut_kinematics(0.0, 0.0, x, 0.0, y, 0.0, v.main_attach_offset_m, v.main_attach_depth_m, v.main_strut_length_m)
    a = geometry.strut_kinematics(0.0, 0.0, x, 0.0, y, 0.0, v.aux_attach_offset_m, v.aux_attach_depth_m, v.aux_strut_length_m)
    assert np.degrees(float(k.angle_rad)) == pytest.approx(46.6, abs=0.5)
    assert np.degrees(float(a.angle_rad)) == pytest.approx(33.0, abs=0.7)
    assert abs(float(k.stroke_m)) < 1e-12 and abs(float(a.stroke_m)) < 1e-12


@pytest.mark.parametrize("cond", [1, 2])
def test_chamber_mass_changes_only_through_the_orifice(drops, cond):
    """Total fluid mass m1 + m2 is conserved to solver tolerance (no mass created by the model)."""
    o = drops[cond]
    total = o["mass1_kg"] + o["mass2_kg"]
    assert np.max(np.abs(total / total[0] - 1.0)) < 1e-6
    # and it does move: chamber 2 gains what chamber 1 loses
    assert np.max(o["mass2_kg"]) > 1.5 * o["mass2_kg"][0]


@pytest.mark.parametrize("cond", [1, 2])
def test_dissipated_work_is_never_negative(drops, cond, mean_params):
    """Orifice dissipation Q*dP_f >= 0 at every sample, and the total energy of the vehicle only falls.

    The vehicle's mechanical energy (kinetic + potential of both masses, without
    the elastic energy stored in the fluid, struts and ground) can rise in a rebound,
    so the check uses the cumulative dissipation of the orifice and the net work:
    energy lost by the vehicle since release minus energy stored >= 0.
    """
    o = drops[cond]
    assert np.min(o["orifice_dissipation_W"]) >= -1e-9
    v = mean_params.vehicle
    mu, md, g = float(v.upper_mass_kg), float(v.lower_mass_kg), float(v.gravity_m_s2)
    mech = o["state"]["mech"]
    ke = 0.5 * mu * mech[:, 1] ** 2 + 0.5 * md * (mech[:, 3] ** 2 + mech[:, 5] ** 2)
    pe = mu * g * mech[:, 0] + md * g * mech[:, 4]
    e = ke + pe
    lost = e[0] - e
    # energy stored elastically: aux strut (K|s|^3/3), ground (Kg d^2.5/2.5), fluid (<= work into the damper)
    k_aux = float(v.aux_elastic_modulus_Pa * v.aux_effective_area_m2 / v.aux_strut_length_m)
    stored_aux = k_aux * np.abs(o["aux_stroke_m"]) ** 3 / 3.0
    depth = np.maximum(-o["yf_m"], 0.0)
    stored_ground = float(v.ground_stiffness_N_m) * depth**2.5 / 2.5
    # work done on the damper, int F_comp ds; what the damper holds elastically is at most this
    f_comp = -o["main_force_N"]
    w_damper = np.concatenate([[0.0], np.cumsum(0.5 * (f_comp[1:] + f_comp[:-1]) * np.diff(o["stroke_m"]))])
    assert np.min(lost - stored_aux - stored_ground - w_damper) > -0.5  # J, trapezoid error
    # the damper absorbs net work over the landing (its hysteresis loop dissipates)
    assert w_damper[-1] > 0.0
    orifice_loss = np.concatenate([[0.0], np.cumsum(0.5 * (o["orifice_dissipation_W"][1:] + o["orifice_dissipation_W"][:-1]) * np.diff(o["t"]))])
    assert np.all(np.diff(orifice_loss) >= -1e-12) and orifice_loss[-1] > 1.0


@pytest.mark.parametrize("cond", [1, 2])
def test_cavitation_occurs_in_the_rod_chamber_at_touchdown(drops, cond, mean_params):
    """Chamber 2 (1.8 cm^3, fed by an orifice column that must first accelerate) cavitates at touchdown."""
    o = drops[cond]
    pv = float(mean_params.constants.vapor_pressure_Pa)
    assert np.max(o["vapor2_m3"]) > 1e-8
    assert np.min(o["p2_Pa"]) > 0.5 * pv  # held near P_v, never below zero
    assert np.max(o["vapor1_m3"]) < 1e-12


@pytest.mark.parametrize("cond", [1, 2])
def test_end_stops_stay_idle(drops, cond):
    o = drops[cond]
    assert np.min(o["stroke_m"]) > -1e-4
    assert np.max(o["stroke_m"]) < 0.08
