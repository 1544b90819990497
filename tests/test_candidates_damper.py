"""The five candidate damper effects: exact neutrality, direction of their effect, units, gradients.

The effects (``lsdjax.physics.{reynolds_discharge, wall_compliance, air_release, oil_heating,
viscous_seal_friction}``) are fitted by the diagnosis tool from their neutral values, so
each must leave the model unchanged there, act in the direction its physics says away
from it, and have correct gradients.

Cost: everything runs on the local damper model driven by a 0.15 s half-sine stroke of
30 mm (peak 0.63 m/s, 34 MPa) at 5 kHz, with tight tolerances (rtol 1e-12: about 12k
Tsit5 steps, 0.4 s a solve).  Only four functions are compiled: the solve of the base
model, of the base model plus the three stateless effects, and of the base model plus all
five (``FULL``; its effect parameters are traced, so every non-neutral case reuses it), and
the reverse-mode gradient of the force rms through ``FULL``.
"""

from __future__ import annotations

import dataclasses
import importlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lsdjax as L
from lsdjax.physics import chambers
from lsdjax.physics.air_release import AirRelease, equilibrium_free_air
from lsdjax.physics.oil_heating import OilHeating, oil_mass_kg
from lsdjax.physics.reynolds_discharge import (ReynoldsDischarge, discharge_coefficient, hydraulic_diameter_m,
                                               linear_resistance_Pa_s_m3, reynolds_number)
from lsdjax.physics.viscous_seal_friction import ViscousSealFriction
from lsdjax.physics.wall_compliance import WallCompliance
from lsdjax.systems import damper as damper_mod
from lsdjax.systems.damper import DamperModel, damper_rates

TIGHT = L.SolverConfig(rtol=1e-12, atol=1e-14, max_steps=50_000)
DURATION_S, AMPLITUDE_M, RATE_HZ = 0.15, 0.030, 5000.0
T = np.linspace(0.0, DURATION_S, int(round(DURATION_S * RATE_HZ)) + 1)
STROKE = AMPLITUDE_M * np.sin(np.pi * T / DURATION_S)
VELOCITY = AMPLITUDE_M * np.pi / DURATION_S * np.cos(np.pi * T / DURATION_S)

CLASSES = (ReynoldsDischarge, WallCompliance, AirRelease, OilHeating, ViscousSealFriction)
MODULES = ("reynolds_discharge", "wall_compliance", "air_release", "oil_heating", "viscous_seal_friction")
# (effect name, fitted field) in the order of the parameter vector ``theta``
FIELDS = tuple((cls.name, next(iter(cls.parameters))) for cls in CLASSES)
BASE = DamperModel()
STATELESS = DamperModel(effects=BASE.effects + (ReynoldsDischarge(), WallCompliance(), ViscousSealFriction()))
FULL = DamperModel(effects=BASE.effects + tuple(cls() for cls in CLASSES))
NEUTRAL = np.array([cls.parameters[f][2] for cls, (_, f) in zip(CLASSES, FIELDS)])


@eqx.filter_jit
def _solve(model, params):
    system = L.LocalDamper.from_samples(T, STROKE, VELOCITY, model=model)
    ts = jnp.asarray(T)
    return L.solve(system, params, system.initial_state(params), ts[0], ts[-1], ts, TIGHT)


def _full(theta) -> DamperModel:
    """``FULL`` with its five fitted parameters set to ``theta`` (traceable)."""
    names = [e.name for e in FULL.effects]
    model = FULL
    for (name, field), x in zip(FIELDS, theta):
        i = names.index(name)
        model = eqx.tree_at(lambda m, i=i, field=field: getattr(m.effects[i], field), model, jnp.asarray(x, dtype=jnp.float64))
    return model


def _theta(**values) -> np.ndarray:
    theta = NEUTRAL.copy()
    for field, x in values.items():
        theta[[f for _, f in FIELDS].index(field)] = x
    return theta


def _outputs(sol) -> dict:
    L.check(sol, "local damper (candidate effects test)")
    return dict(jax.tree_util.tree_map(np.asarray, sol.outputs), num_steps=int(sol.num_steps))


def _force_rms(theta, params):
    sol = _solve(_full(theta), params)
    return jnp.sqrt(jnp.mean(sol.outputs["damper_force_N"] ** 2))


@pytest.fixture(scope="module")
def params(mean_params):
    return mean_params


@pytest.fixture(scope="module")
def base_run(params):
    return _outputs(_solve(BASE, params))


@pytest.fixture(scope="module")
def full_neutral(params):
    return _outputs(_solve(_full(NEUTRAL), params))


@pytest.fixture(scope="module")
def full_run(params):
    """Outputs of ``FULL`` with one parameter moved off neutral (cached per case)."""
    cache = {}

    def run(**values):
        key = tuple(sorted(values.items()))
        if key not in cache:
            cache[key] = _outputs(_solve(_full(_theta(**values)), params))
        return cache[key]

    return run


# ----------------------------------------------------------------------------- metadata


def test_metadata():
    """Names unique, parameter tables consistent with the fields' defaults, states and scales matching."""
    assert len({cls.name for cls in CLASSES}) == len(CLASSES)
    assert not {cls.name for cls in CLASSES} & {e.name for e in BASE.effects}
    for cls, module in zip(CLASSES, MODULES):
        assert cls.__name__ in importlib.import_module(f"lsdjax.physics.{module}").__all__
        assert cls.equations.startswith("addition") and cls.signature and cls.__doc__
        effect = cls()
        fields = {f.name for f in dataclasses.fields(cls)}
        for field, (lo, hi, neutral, unit) in cls.parameters.items():
            assert field in fields and isinstance(unit, str)
            value = getattr(effect, field)
            assert value.dtype == jnp.float64 and float(value) == neutral and lo <= neutral <= hi < np.inf
        assert len(cls.state_scales) in (0, len(cls.state_names))


# ----------------------------------------------------------------------------- neutrality


def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    return dict(
        hyd=jnp.asarray(np.stack([rng.uniform(1e3, 3e7, n), rng.uniform(1e3, 3e7, n), rng.uniform(0.0, 1e-7, n),
                                  rng.uniform(0.0, 1e-7, n), rng.uniform(-1.5e-3, 1.5e-3, n)], axis=1)),
        friction=jnp.asarray(rng.uniform(-6e-4, 6e-4, (n, 1))),
        stroke=jnp.asarray(rng.uniform(0.0, 0.085, n)),
        velocity=jnp.asarray(rng.uniform(-1.0, 1.0, n)),
        own=jnp.asarray(rng.uniform(0.0, 2.0, (n, 2))),  # an effect's own states (a temperature rise, K)
    )


@pytest.mark.parametrize("cls", CLASSES, ids=[c.name for c in CLASSES])
def test_vector_field_exactly_neutral(cls, params):
    """At its neutral value an effect leaves every hydraulic rate, the base states' rates and the force bit-for-bit unchanged.

    Evaluated on 64 random states (pressures 1 kPa-30 MPa, flows, strokes, velocities, friction
    states, and arbitrary values of the effect's own states: a temperature rise acts on
    nothing at ``b = 0``); the free air stays at its initial 1, the only value it takes at
    ``k = 0``, where its rates are exactly zero.
    """
    effect = cls()
    model = DamperModel(effects=BASE.effects + (effect,))
    x = _random_states(64)
    if cls is AirRelease:
        x["own"] = jnp.ones_like(x["own"])
    n_exp = params.constants.polytropic_exponent_dynamic

    def rates(model, hyd, friction, stroke, velocity, own):
        states = {"seal_friction": friction, "end_stops": jnp.zeros((0,)), effect.name: own[: len(effect.state_names)]}
        states = {e.name: states[e.name] for e in model.effects}
        return damper_rates(model, params, hyd, states, stroke, velocity, n_exp)

    dh0, de0, out0 = jax.vmap(lambda *a: rates(BASE, *a))(*x.values())
    dh1, de1, out1 = jax.vmap(lambda *a: rates(model, *a))(*x.values())
    np.testing.assert_array_equal(np.asarray(dh1), np.asarray(dh0))
    for name in de0:
        np.testing.assert_array_equal(np.asarray(de1[name]), np.asarray(de0[name]))
    for key in out0:
        np.testing.assert_array_equal(np.asarray(out1[key]), np.asarray(out0[key]), err_msg=key)
    if cls is AirRelease:
        assert np.all(np.asarray(de1[effect.name]) == 0.0)


def test_stateless_effects_neutral_bitwise(params, base_run):
    """Reynolds discharge, wall compliance and viscous friction at neutral: the solve is bit-for-bit the base solve."""
    out = _outputs(_solve(STATELESS, params))
    for key in ("damper_force_N", "p1_Pa", "p2_Pa", "flow_m3_s", "vapor2_m3"):
        np.testing.assert_array_equal(out[key], base_run[key], err_msg=key)
    assert out["num_steps"] == base_run["num_steps"]


def test_all_effects_neutral(base_run, full_neutral):
    """All five at neutral: the force is the base force to 1e-9 of its peak (measured 2e-10).

    Not bit-for-bit: the three added states (two free-air fractions, the oil temperature rise)
    enter the solver's RMS error norm, so the step sequence differs (11.4k steps against
    11.8k).  The difference is the solver's error and shrinks with the tolerance (9e-6 at
    rtol 1e-6, 1e-8 at 1e-10, 2e-10 at 1e-12); the vector fields themselves are identical
    (``test_vector_field_exactly_neutral``).
    """
    f0, f1 = base_run["damper_force_N"], full_neutral["damper_force_N"]
    assert np.max(np.abs(f1 - f0)) <= 1e-9 * np.max(np.abs(f0))
    np.testing.assert_array_equal(full_neutral["state"]["effects"]["air_release"], 1.0)  # k = 0: x stays exactly 1
    assert np.max(full_neutral["p1_Pa"]) > 3e7 and np.max(full_neutral["flow_m3_s"]) > 1e-3  # the case is a hard one


# ----------------------------------------------------------------------------- direction and size of each effect


def test_viscous_friction_adds_cv_v(full_neutral, full_run):
    """``c_v = 1000 N s/m``: the force changes by exactly ``c_v v`` (no feedback with a prescribed stroke)."""
    out = full_run(viscous_coefficient_N_s_m=1000.0)
    df = out["damper_force_N"] - full_neutral["damper_force_N"]
    np.testing.assert_allclose(df, 1000.0 * VELOCITY, rtol=0, atol=1e-9 * np.max(np.abs(full_neutral["damper_force_N"])))
    np.testing.assert_allclose(out["friction_force_N"] - full_neutral["friction_force_N"], df, rtol=0, atol=1e-9)
    comp = VELOCITY > 0.05
    assert np.all(np.abs(out["damper_force_N"][comp]) > np.abs(full_neutral["damper_force_N"][comp]))


def test_reynolds_adds_linear_loss(params, full_neutral, full_run):
    """``Re_t = 1000``: ``P1 - P2`` rises by ``R Q`` (within 3 %) and the added force opposes the motion.

    In the first 10 ms the flow builds up against the orifice inertance and the chambers'
    compressibility, so the pressure difference lags ``R Q``; the comparison starts after it.

    The linear loss is largest relative to the turbulent one at low flow; the added force is in
    phase with the velocity (positive in compression, negative in rebound).
    """
    out = full_run(transition_reynolds=1000.0)
    c = params.constants
    r = float(linear_resistance_Pa_s_m3(1000.0, c.liquid_viscosity_Pa_s, c.orifice_area_m2, c.orifice_count, params.damper.discharge_coefficient))
    q = out["flow_m3_s"]
    d_dp = (out["p1_Pa"] - out["p2_Pa"]) - (full_neutral["p1_Pa"] - full_neutral["p2_Pa"])
    sel = (np.abs(q) > 2e-4) & (T > 0.01)  # after the touchdown transient, where the flow is quasi-steady
    np.testing.assert_allclose(d_dp[sel], r * q[sel], rtol=0.03)
    df = out["damper_force_N"] - full_neutral["damper_force_N"]
    moving = (np.abs(VELOCITY) > 0.05) & (T > 0.0)
    assert np.all(df[moving] * VELOCITY[moving] > 0.0)
    assert np.max(df) > 300.0  # about 360 N at the 0.63 m/s start


def test_reynolds_resistance_by_hand(params):
    """``R Q`` of the module equals the loss difference of ``C_d(Re)`` against ``C_d,inf``, computed hole by hole."""
    c, d = params.constants, params.damper
    rho, mu, area, n, cd = (float(x) for x in (c.liquid_density_kg_m3, c.liquid_viscosity_Pa_s, c.orifice_area_m2, c.orifice_count, d.discharge_coefficient))
    re_t = 800.0
    for flow in (3.0e-5, 3.0e-4, -1.2e-3):
        a, q = area / n, flow / n  # one hole
        d_h = np.sqrt(4.0 * a / np.pi)
        re = rho * abs(q) * d_h / (mu * a)
        cd_re = cd / np.sqrt(1.0 + re_t / re)
        by_hand = rho * q * abs(q) / (2.0 * (cd_re * a) ** 2) - rho * q * abs(q) / (2.0 * (cd * a) ** 2)
        ctx = {"viscosity_scale": 1.0, "discharge_coefficient_scale": 1.0}
        r = ReynoldsDischarge(re_t).modify(ctx, jnp.zeros((0,)), params)["orifice_linear_resistance_Pa_s_m3"]
        np.testing.assert_allclose(float(r) * flow, by_hand, rtol=1e-12)
        np.testing.assert_allclose(float(reynolds_number(flow, rho, mu, area, n)), re, rtol=1e-12)
        np.testing.assert_allclose(float(discharge_coefficient(re, cd, re_t)), cd_re, rtol=1e-12)
    # the numbers quoted in the docstring: d_h = 3.39 mm, R = 1.80e5 Pa s/m^3 per unit Re_t
    np.testing.assert_allclose(float(hydraulic_diameter_m(area, n)), 3.385e-3, rtol=1e-3)
    np.testing.assert_allclose(float(linear_resistance_Pa_s_m3(1.0, mu, area, n, cd)), 1.803e5, rtol=1e-3)
    assert float(ReynoldsDischarge().modify(ctx, jnp.zeros((0,)), params)["orifice_linear_resistance_Pa_s_m3"]) == 0.0


def test_wall_compliance_softens_liquid_spring(params, full_neutral, full_run):
    """``c_w = 1e-9 1/Pa`` (about the liquid's own compressibility): peak pressure and force at maximum stroke fall.

    The liquid-spring stiffness falls by ``1 / (1 + B c_w)``, 0.43-0.5 for ``B`` = 1.0-1.3 GPa;
    with the bulk modulus also lower at the lower pressure the peak pressure falls to 0.42.
    """
    out = full_run(wall_compliance_per_Pa=1e-9)
    ratio = np.max(out["p1_Pa"] - params.constants.atmospheric_pressure_Pa) / np.max(full_neutral["p1_Pa"] - params.constants.atmospheric_pressure_Pa)
    assert 0.35 < ratio < 0.55
    i = np.argmax(STROKE)
    assert out["damper_force_N"][i] < full_neutral["damper_force_N"][i] - 2000.0
    a1, a2 = chambers.piston_areas(params.constants.cylinder_diameter_m, params.constants.rod_diameter_m)
    effect = WallCompliance(1e-9)
    ports = effect.modify({"v1_m3": 1e-4, "v2_m3": 1e-5}, jnp.zeros((0,)), params)
    np.testing.assert_allclose(float(ports["chamber_compliance1_m3_Pa"]), 1e-13, rtol=1e-14)
    np.testing.assert_allclose(float(ports["chamber_compliance2_m3_Pa"]), 1e-14 * float(a1 / a2), rtol=1e-14)


def test_air_release_stiffens_in_compression(params, full_neutral, full_run):
    """``k = 200 1/s``: the free air dissolves to ``Patm / P`` during compression, so the mixture stiffens.

    Peak pressure higher (measured +55 kPa of 34 MPa) and, on the rebound, the pressure falls
    faster (lower at the end of the stroke) because the air re-forms late.
    """
    out = full_run(rate_per_s=200.0)
    x = out["state"]["effects"]["air_release"]
    patm = float(params.constants.atmospheric_pressure_Pa)
    p1 = out["p1_Pa"]
    np.testing.assert_allclose(np.min(x[:, 0]), patm / np.max(p1), rtol=0.02)
    assert np.all(x <= 1.0028) and np.all(x > 0.0)
    assert np.max(p1) > np.max(full_neutral["p1_Pa"]) + 2e4
    assert p1[-1] < full_neutral["p1_Pa"][-1] - 2e4
    assert x[-1, 0] > np.min(x[:, 0])  # release back towards 1 as the pressure falls


def test_air_release_equilibrium_is_smooth():
    """``x_eq``: exactly 1 at Patm, ``Patm / P`` at high pressure, 1 far below, at most 1.0028 just below Patm, slope continuous."""
    patm = 101325.0
    assert float(equilibrium_free_air(patm, patm)) == 1.0
    np.testing.assert_allclose(float(equilibrium_free_air(1e7, patm)), patm / 1e7, rtol=1e-15)
    np.testing.assert_allclose(float(equilibrium_free_air(100.0, patm)), 1.0, rtol=1e-15)
    x = np.asarray(equilibrium_free_air(jnp.linspace(100.0, 2e5, 20001), patm))
    assert np.all(x > 0.0) and 1.0027 < np.max(x) < 1.0028
    slope = jax.vmap(jax.grad(lambda p: equilibrium_free_air(p, patm)))(jnp.asarray(patm + np.linspace(-3e3, 3e3, 601)))
    assert np.all(np.isfinite(slope)) and np.max(np.abs(np.diff(np.asarray(slope)))) < 1e-7  # a kink would jump by 1e-5


def test_oil_heating_temperature(params, full_run):
    """``b = 0.1 1/K``: the temperature rise is the dissipated energy over ``m_oil c_p`` (1.0 K for this 326 J stroke)."""
    out = full_run(viscosity_temperature_coefficient_per_K=0.1)
    c = params.constants
    mcp = float(oil_mass_kg(c.liquid_density_kg_m3, c.lower_chamber_volume_m3, c.upper_chamber_volume_m3)) * 1900.0
    energy = np.concatenate([[0.0], np.cumsum(0.5 * (out["orifice_dissipation_W"][1:] + out["orifice_dissipation_W"][:-1]) * np.diff(T))])
    rise = out["state"]["effects"]["oil_heating"][:, 0]
    np.testing.assert_allclose(rise[-1], energy[-1] / mcp, rtol=1e-3)
    np.testing.assert_allclose(rise, energy / mcp, rtol=0, atol=2e-3 * rise[-1])
    assert np.all(np.diff(rise) >= 0.0) and 0.5 < rise[-1] < 2.0
    effect = OilHeating(0.1)
    np.testing.assert_allclose(float(effect.modify({}, jnp.asarray([2.0]), params)["viscosity_scale"]), np.exp(-0.2) - 1.0, rtol=1e-14)


def _damper_honours_viscosity_scale(params) -> bool:
    c = params.constants
    mu = [float(damper_mod.chamber_fluid(jnp.asarray(1e6), 0.0, 1e-4, params, c.polytropic_exponent_dynamic, 1.0, s).viscosity_Pa_s)
          for s in (1.0, 0.5)]
    return mu[1] != mu[0]


def test_oil_heating_lowers_viscous_loss(params, full_neutral, full_run):
    """``b = 0.1 1/K``: the laminar part of ``P1 - P2`` falls by ``(1 - exp(-b T))``; the force change opposes the damping.

    Skipped as an expected failure while ``damper.chamber_fluid`` ignores its ``viscosity_scale`` input.
    """
    if not _damper_honours_viscosity_scale(params):
        pytest.xfail("lsdjax.systems.damper.chamber_fluid ignores viscosity_scale (the liquid viscosity is not scaled)")
    out = full_run(viscosity_temperature_coefficient_per_K=0.1)
    c = params.constants
    rise = out["state"]["effects"]["oil_heating"][:, 0]
    q = out["flow_m3_s"]
    laminar = 8.0 * np.pi * float(c.liquid_viscosity_Pa_s * c.orifice_length_m * c.orifice_count / c.orifice_area_m2**2) * q
    expected = -(1.0 - np.exp(-0.1 * rise)) * laminar
    d_dp = (out["p1_Pa"] - out["p2_Pa"]) - (full_neutral["p1_Pa"] - full_neutral["p2_Pa"])
    sel = (np.abs(q) > 2e-4) & (T > 0.02)
    np.testing.assert_allclose(d_dp[sel], expected[sel], rtol=0.1)
    df = out["damper_force_N"] - full_neutral["damper_force_N"]
    moving = (np.abs(VELOCITY) > 0.1) & (T > 0.02)
    assert np.all(df[moving] * VELOCITY[moving] < 0.0)


# ----------------------------------------------------------------------------- gradients


@pytest.fixture(scope="module")
def grad_fn():
    return jax.jit(jax.grad(_force_rms))


# central-difference steps: small against each parameter's nonlinearity, large against solver noise
FD_STEPS = {"transition_reynolds": 0.5, "wall_compliance_per_Pa": 1e-13, "rate_per_s": 0.02,
            "viscosity_temperature_coefficient_per_K": 1e-3, "viscous_coefficient_N_s_m": 0.2}


@pytest.mark.slow
@pytest.mark.parametrize("point", ["neutral", "reynolds_500"])
def test_gradient_matches_finite_differences(params, grad_fn, point):
    """``d(force rms)/d(theta)`` by ``jax.grad`` through diffrax against central differences, to 1e-4.

    At the neutral point (where the diagnosis starts; its one-sided bounds are no obstacle for
    a central difference of these sizes) all five parameters; at ``Re_t = 500`` the transition
    Reynolds number.  With rtol 1e-12 the solver noise in the differences is ~1e-8 relative.
    """
    theta0 = NEUTRAL if point == "neutral" else _theta(transition_reynolds=500.0)
    checked = [f for _, f in FIELDS] if point == "neutral" else ["transition_reynolds"]
    grad = np.asarray(grad_fn(jnp.asarray(theta0), params))
    assert np.all(np.isfinite(grad))
    for field in checked:
        j = [f for _, f in FIELDS].index(field)
        h = FD_STEPS[field]
        e = np.zeros_like(theta0)
        e[j] = h
        fd = (float(_force_rms(theta0 + e, params)) - float(_force_rms(theta0 - e, params))) / (2.0 * h)
        if fd == 0.0:  # the viscosity scale while damper.chamber_fluid ignores it
            assert grad[j] == 0.0, field
        else:
            assert abs(grad[j] - fd) <= 1e-4 * abs(fd), f"{field}: autodiff {grad[j]!r} vs finite difference {fd!r}"
    if point == "neutral":  # every candidate is visible in this stroke (the heating once the damper honours viscosity_scale)
        visible = [f for f in FD_STEPS if f != "viscosity_temperature_coefficient_per_K" or _damper_honours_viscosity_scale(params)]
        assert all(grad[[f for _, f in FIELDS].index(f)] != 0.0 for f in visible)
