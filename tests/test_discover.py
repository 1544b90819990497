"""Learned residual + sparse regression (lsdjax.physics.learned_residual, lsdjax.diagnose._discover).

The recovery test uses a toy ODE (mass-spring with quadratic damping), not the landing
model: the network is trained on a noisy trajectory mismatch and sparse regression must
name the missing ``v|v|`` term.
"""

import time

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lsdjax as L
from lsdjax.diagnose._discover import SparseForm, TrainingError, effective_samples, library, sparse_form, stlsq, train
from lsdjax.physics import describe
from lsdjax.physics.learned_residual import LearnedForce

# toy: x'' = -K x - C v|v| (true); the model knows only x'' = -K x + learned(x, v)
K, C = 4.0, 0.3
T1, NSAVE = 6.0, 200
TS = jnp.linspace(0.0, T1, NSAVE)
Y0S = jnp.array([[1.0, 0.0], [2.0, 0.0], [0.0, 3.0]])  # three releases: the learned term sees a 2-D region of (x, v)
NOISE = 0.01


def _trajectories(accel):
    """Save-point states ``(len(Y0S), NSAVE, 2)`` of ``x'' = -K x + accel(x, v)``, Tsit5."""
    def one(y0):
        term = diffrax.ODETerm(lambda t, y, a: jnp.stack([y[1], -K * y[0] + accel(y[0], y[1])]))
        sol = diffrax.diffeqsolve(term, diffrax.Tsit5(), 0.0, T1, 0.01, y0, saveat=diffrax.SaveAt(ts=TS),
                                  stepsize_controller=diffrax.PIDController(rtol=1e-7, atol=1e-9), max_steps=4096)
        return sol.ys

    return jax.vmap(one)(Y0S)


def _accel(model):
    return lambda x, v: model({"x_m": x, "v_m_s": v}, jnp.zeros(0), None)[0]["accel_m_s2"]


@pytest.fixture(scope="module")
def toy():
    truth = _trajectories(lambda x, v: -C * v * jnp.abs(v))
    obs = truth + NOISE * jax.random.normal(jax.random.key(1), truth.shape)
    model0 = LearnedForce.init("accel_m_s2", ("x_m", "v_m_s"), [1.0, 3.0], 3.0, jax.random.key(0))

    def loss(model):
        return jnp.mean((_trajectories(_accel(model)) - obs) ** 2)

    t = time.perf_counter()
    model, history = train(loss, model0, steps=600, learning_rate=3e-2)
    seconds = time.perf_counter() - t
    ys = np.asarray(_trajectories(_accel(model)))
    feats = {"x_m": ys[..., 0].ravel(), "v_m_s": ys[..., 1].ravel()}
    learned = np.asarray(model.evaluate(feats))
    form = sparse_form(feats, learned, target_name="a", target_units="m/s^2")
    print(f"\ntoy: trained in {seconds:.1f} s, loss {history[0]:.3g} -> {history.min():.3g}; {form.text}; R^2 {form.r2:.4f}")
    return dict(model0=model0, model=model, history=history, form=form, feats=feats, learned=learned)


@pytest.mark.slow
def test_training_fits_the_trajectories_to_the_noise(toy):
    h = toy["history"]
    assert h.shape == (601,)
    assert h[0] > 100 * NOISE ** 2  # without the learned term the model is far off
    assert h.min() < 2.0 * NOISE ** 2  # trained: mismatch at the noise level
    # the best model is returned and it is the trained network, not the initial one
    assert not np.allclose(np.asarray(toy["model"].net.layers[-1].weight), 0.0)
    # the fixed normalisations were not trained
    np.testing.assert_array_equal(np.asarray(toy["model"].input_scales), np.asarray(toy["model0"].input_scales))
    assert float(toy["model"].force_scale_N) == float(toy["model0"].force_scale_N)


@pytest.mark.slow
def test_sparse_form_recovers_the_missing_quadratic_damping(toy):
    form = toy["form"]
    assert form.terms[0] == "v_m_s*|v_m_s|"  # dominant term
    coef = form.coefficients[0]
    assert abs(coef - (-C)) <= 0.2 * C, form.text
    assert form.r2 > 0.9
    assert form.n_terms <= 3, form.text  # a sparse form, not the whole library
    assert "1/m * v_m_s*|v_m_s|" in form.text  # (m/s^2) / (m/s)^2
    d = form.to_dict()
    assert d["terms"] == form.terms and isinstance(d["coefficients"][0], float) and isinstance(d["r2"], float)
    # the learned term itself is close to the true one along the trajectories
    v = toy["feats"]["v_m_s"]
    truth = -C * v * np.abs(v)
    assert np.sqrt(np.mean((toy["learned"] - truth) ** 2)) < 0.1 * np.sqrt(np.mean(truth ** 2))


def test_stlsq_recovers_a_sparse_linear_model():
    rng = np.random.default_rng(3)
    n, k = 400, 10
    scales = np.geomspace(1e-3, 1e3, k)  # columns of very different magnitudes: normalisation matters
    theta = rng.standard_normal((n, k)) * scales
    true = np.zeros(k)
    true[[1, 4, 8]] = np.array([1.0, -0.7, 0.5]) / scales[[1, 4, 8]]  # each contributes O(1)
    clean = theta @ true
    y = clean + 0.02 * np.std(clean) * rng.standard_normal(n)
    coefs = stlsq(theta, y, threshold=0.05)
    assert set(np.flatnonzero(coefs)) == {1, 4, 8}
    np.testing.assert_allclose(coefs[[1, 4, 8]], true[[1, 4, 8]], rtol=0.05)
    # a threshold above every normalised coefficient leaves nothing; zero keeps everything
    assert not np.any(stlsq(theta, y, threshold=10.0))
    assert np.count_nonzero(stlsq(theta, y, threshold=0.0)) == k


def test_sparse_form_exact_library_function():
    rng = np.random.default_rng(0)
    s, v = rng.uniform(0.0, 0.08, 300), rng.uniform(-2.0, 2.0, 300)
    f = 212.0 * v + 35.1 * v * np.abs(v) - 1.0e4 * s * v
    form = sparse_form({"stroke_m": s, "velocity_m_s": v}, f, target_units="N")
    assert sorted(form.terms) == sorted(["velocity_m_s", "velocity_m_s*|velocity_m_s|", "stroke_m*velocity_m_s"])
    got = dict(zip(form.terms, form.coefficients))
    assert got["velocity_m_s"] == pytest.approx(212.0, rel=1e-4)
    assert got["velocity_m_s*|velocity_m_s|"] == pytest.approx(35.1, rel=1e-4)
    assert form.r2 == pytest.approx(1.0, abs=1e-9)
    assert "212 N s/m * velocity_m_s" in form.text and "35.1 N s^2/m^2 * velocity_m_s*|velocity_m_s|" in form.text
    assert form.text.startswith("F = -1e+04 N s/m^2 * stroke_m*velocity_m_s + ")  # sorted by contribution
    assert isinstance(form, SparseForm) and form.n_terms == 3


def test_library_terms():
    lib = library({"a": np.array([1.0, -2.0]), "b": np.array([3.0, 0.5])}, degree=2)
    assert list(lib) == ["1", "a", "b", "a^2", "a*b", "b^2", "a*|a|", "a^3", "b*|b|", "b^3"]
    np.testing.assert_array_equal(lib["a*|a|"], [1.0, -4.0])
    np.testing.assert_array_equal(lib["a*b"], [3.0, -1.0])
    np.testing.assert_array_equal(lib["b^3"], [27.0, 0.125])
    assert "a^2*b" in library({"a": np.ones(2), "b": np.ones(2)}, degree=3)


def test_effective_samples():
    t = np.linspace(0.0, 10.0, 1000)
    assert effective_samples(np.sin(t)) < 10  # smooth residual: few independent samples
    assert effective_samples(np.random.default_rng(0).standard_normal(1000)) > 800  # white noise: about n


def test_train_stops_on_non_finite_loss():
    def loss(m):
        return jnp.where(m["w"] > 0.5, jnp.nan, (m["w"] - 2.0) ** 2)  # finite until w crosses 0.5

    with pytest.raises(TrainingError, match=r"non-finite loss .* at step \d+") as err:
        train(loss, {"w": jnp.asarray(0.0)}, steps=100, learning_rate=0.1)
    assert err.value.step > 0
    assert float(err.value.model["w"]) <= 0.5  # the best finite model is attached


def test_train_stops_on_a_plateau_and_not_before():
    """A loss that reaches its floor early stops ``patience`` steps after the floor; a loss still
    falling by more than ``min_gain`` per ``patience`` steps runs every step."""
    def floor(m):
        return 1.0 + (m["w"] - 0.3) ** 2  # the floor 1.0 is reached within a few dozen steps

    _, h = train(floor, {"w": jnp.asarray(0.0)}, steps=400, learning_rate=0.05, patience=20, min_gain=1e-3)
    assert 20 < len(h) - 1 < 400 and abs(h.min() - 1.0) < 1e-3
    # the stop came once 20 steps gained less than 1e-3 of the first loss, and not earlier
    assert min(h[:-20]) - h.min() < 1e-3 * h[0]
    assert min(h[:-21]) - min(h[:-1]) >= 1e-3 * h[0] or len(h) - 1 == 20

    def slope(m):
        return 10.0 - m["w"]  # falls by 0.05 a step for ever

    _, h = train(slope, {"w": jnp.asarray(0.0)}, steps=100, learning_rate=0.05, patience=20, min_gain=1e-3)
    assert len(h) == 101
    with pytest.raises(ValueError, match="patience"):
        train(slope, {"w": jnp.asarray(0.0)}, steps=10, patience=0)


def _perturbed(lf):
    """``lf`` with a non-zero last layer (as after training)."""
    return eqx.tree_at(lambda m: m.net.layers[-1].weight, lf, jnp.full_like(lf.net.layers[-1].weight, 0.1))


def test_untrained_learned_force_is_neutral_in_the_damper():
    params = L.Parameters()
    base = L.DamperModel()
    lf = LearnedForce.init("damper_force_N", ("stroke_m", "velocity_m_s", "p1_Pa"), [0.05, 1.0, 1.0e6], 1.0e3, jax.random.key(2))
    assert lf.name == "learned_residual" and lf.equations == "addition" and lf.ports == ("damper_force_N",)
    assert "learned_residual: eqs addition; ports damper_force_N" in describe(lf)
    with_lf = L.DamperModel(effects=base.effects + (lf,))
    stroke, velocity, n = jnp.asarray(0.02), jnp.asarray(1.5), params.constants.polytropic_exponent_dynamic

    def rates(model):
        hyd, states = model.initial_state(params)
        hyd = hyd.at[0].set(2.0e6)
        return L.systems.damper_rates(model, params, hyd, states, stroke, velocity, n)

    d0, e0, out0 = rates(base)
    d1, e1, out1 = rates(with_lf)
    assert e1["learned_residual"].shape == (0,)
    assert float(out1["damper_force_N"]) == float(out0["damper_force_N"])  # exactly neutral
    np.testing.assert_array_equal(np.asarray(d1), np.asarray(d0))
    # a non-zero network adds exactly its own output to the port
    lf2 = _perturbed(lf)
    _, _, out2 = rates(L.DamperModel(effects=base.effects + (lf2,)))
    extra = float(lf2.evaluate({"stroke_m": stroke, "velocity_m_s": velocity, "p1_Pa": jnp.asarray(2.0e6)}))
    assert extra != 0.0
    assert float(out2["damper_force_N"]) == pytest.approx(float(out0["damper_force_N"]) + extra, rel=1e-12, abs=1e-9)


def test_learned_force_input_stage_and_errors():
    lf = LearnedForce.init("orifice_linear_resistance_Pa_s_m3", ("flow_m3_s",), [1e-4], 1e9, jax.random.key(0), stage="input")
    lf = _perturbed(lf)
    ctx = {"flow_m3_s": jnp.asarray(2e-4)}
    assert lf(ctx, jnp.zeros(0), None)[0] == {}
    assert float(lf.modify(ctx, jnp.zeros(0), None)["orifice_linear_resistance_Pa_s_m3"]) != 0.0
    with pytest.raises(KeyError, match="flow_m3_s"):
        lf.modify({"stroke_m": jnp.asarray(0.0)}, jnp.zeros(0), None)
    with pytest.raises(ValueError, match="input_scales"):
        LearnedForce.init("damper_force_N", ("stroke_m",), [0.0], 1.0, jax.random.key(0))


def test_learned_force_on_the_landing_body_port():
    params = L.Parameters()
    lf = _perturbed(LearnedForce.init("body_force_N", ("body_v_m_s", "main_stroke_m"), [1.0, 0.05], 100.0, jax.random.key(0)))
    base = L.Landing()
    with_lf = L.Landing(effects=base.effects + (lf,))
    d0, out0 = base.rates(0.0, base.initial_state(params, 0.04, 1.0), params)
    y1 = with_lf.initial_state(params, 0.04, 1.0)
    d1, _ = with_lf.rates(0.0, y1, params)
    extra = float(lf.evaluate({"body_v_m_s": y1["mech"][1], "main_stroke_m": out0["stroke_m"]}))
    assert extra != 0.0
    # an upward force on the body: its acceleration grows by F / m_u, nothing else in the mechanics changes
    accel = float(d1["mech"][1] - d0["mech"][1])
    assert accel == pytest.approx(extra / float(params.vehicle.upper_mass_kg), rel=1e-10)
    np.testing.assert_array_equal(np.asarray(d1["mech"])[[0, 2, 3, 4, 5]], np.asarray(d0["mech"])[[0, 2, 3, 4, 5]])
