"""The fit's main-force gains and the local model's calibration, piece by piece (fast: no identification;
the whole fits are in tests/test_fit.py and tests/test_fit_campaigns.py)."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import lsdjax as L
from lsdjax.data import Gain, load_dataset, remove_gains
from lsdjax.fit import LocalModelBias, calibrated
from lsdjax.fit._identify import CALIBRATION_LARGE, calibration_notes, gain_notes
from lsdjax.fit._problems import DropData, main_force_gain
from lsdjax.fit._stages import StageResult
from lsdjax.nuisance import GAIN_BOUNDS

from conftest import ROOT

BUNDLED = ROOT / "data" / "synthetic-campaign"


def _data(model, force, weight=None):
    weight = np.ones_like(force) if weight is None else weight
    norm = np.sqrt(np.sum(weight * force * force, axis=-1))
    norm = np.where(norm > 0, norm, 1.0)  # as drop_data: a condition not recorded has norm 1 and zero weight
    return DropData(None, None, None, jnp.asarray(force), jnp.asarray(weight), jnp.asarray(norm)), jnp.asarray(model)


def test_main_force_gain_is_the_least_squares_scale_over_the_conditions():
    rng = np.random.default_rng(3)
    model = rng.normal(size=(2, 400)) * np.array([[1.0], [3.0]])
    force = 1.03 * model + 0.01 * rng.normal(size=model.shape)
    data, m = _data(model, force)
    g, precision = main_force_gain(m, data)
    # the same weighted least squares by hand: sum over conditions of (g m - f)^2 / norm_c^2
    norm2 = np.sum(force * force, axis=-1, keepdims=True)
    expect = np.sum(model * force / norm2) / np.sum(model * model / norm2)
    assert float(g) == pytest.approx(expect, rel=1e-12) and abs(float(g) - 1.03) < 1e-3
    assert float(precision) == pytest.approx(np.sum(model * model / norm2), rel=1e-12)
    # zero weight: a condition not recorded does not inform the gain
    w = np.ones_like(force)
    w[1] = 0.0
    data, m = _data(model, np.where(w > 0, force, 5.0 * model), w)
    assert float(main_force_gain(m, data)[0]) == pytest.approx(np.sum(model[0] * force[0]) / np.sum(model[0] ** 2), rel=1e-9)


def test_main_force_gain_is_clipped_to_a_miscalibration_and_is_one_without_signal():
    model = np.linspace(1.0, 2.0, 50)[None]
    data, m = _data(model, 5.0 * model)
    assert float(main_force_gain(m, data)[0]) == GAIN_BOUNDS[1]
    data, m = _data(np.zeros_like(model), model)
    assert float(main_force_gain(m, data)[0]) == 1.0


def test_remove_gains_divides_the_named_main_forces_of_every_drop_only():
    ds = load_dataset(BUNDLED)
    out = remove_gains(ds, [Gain("main_force_N", 2, 1.02, 0.001, ("drop-c1", "drop-c2"))])
    for a, b in zip(ds.drops(), out.drops()):
        np.testing.assert_allclose(b.main_force_N[2], a.main_force_N[2] / 1.02, rtol=1e-15)
        np.testing.assert_array_equal(b.main_force_N[1], a.main_force_N[1])
        np.testing.assert_array_equal(b.aux_force_N[2], a.aux_force_N[2])
    for a, b in zip(ds.quasi_static(), out.quasi_static()):
        np.testing.assert_array_equal(a.force_N, b.force_N)
    assert Gain("main_force_N", 1, 1.01, 0.002, ()).significant and not Gain("main_force_N", 1, 1.004, 0.002, ()).significant


def _stage(cd=0.65, cd_se=0.0013, gain=(1.01, 0.001)):
    return StageResult("drop", ("discharge_coefficient",), [1], {1: {"discharge_coefficient": cd}},
                       {1: {"discharge_coefficient": cd_se}}, {}, {}, {1: True}, 3, {1: 1}, 1, np.zeros((4, 1)), {},
                       nuisance={1: {"main_force_gain": gain}})


def test_the_calibration_divides_out_the_bias_and_adds_its_error():
    bias = LocalModelBias({1: 0.98}, {1: 0.002}, {1: 1.006}, {1: 0.0005}, seed=0)
    out = calibrated(_stage(), bias)
    assert out.params[1]["discharge_coefficient"] == pytest.approx(0.65 / 0.98, rel=1e-12)
    rel = np.hypot(0.0013 / 0.65, 0.002 / 0.98)
    assert out.std_error[1]["discharge_coefficient"] == pytest.approx(0.65 / 0.98 * rel, rel=1e-12)
    g, se = out.nuisance[1]["main_force_gain"]
    assert g == pytest.approx(1.01 / 1.006, rel=1e-12) and se == pytest.approx(g * np.hypot(0.001 / 1.01, 0.0005 / 1.006))
    # the stage's own result is left as it was (a checkpoint of it stays the uncalibrated optimum)
    assert _stage().params[1]["discharge_coefficient"] == 0.65


def test_the_notes_name_significant_and_loose_gains_and_a_bias_too_large_for_one_step():
    gains = [Gain("main_force_N", 1, 1.02, 0.001, ("drop-c1",)), Gain("main_force_N", 2, 1.0, 0.05, ("drop-c1",))]
    notes = " ".join(gain_notes(gains, True))
    assert "1 of 2 main-force transducers" in notes and "leg 1 1.0200" in notes
    assert "do not pin leg 2" in notes and "aux-strut force gains are not estimated" in notes
    assert gain_notes(gains, False) == []
    small = LocalModelBias({1: 0.985}, {1: 0.002}, {1: 1.006}, {1: 0.0005}, seed=0)
    big = dataclasses.replace(small, cd_factor={1: 1 - 2 * CALIBRATION_LARGE})
    assert "one correction step is not enough" not in " ".join(calibration_notes(small, False))
    assert "one correction step is not enough" in " ".join(calibration_notes(big, False))
    assert "not calibrated" in " ".join(calibration_notes(small, True))


def test_simulated_drops_are_the_3dof_landings_of_each_legs_set_with_the_records_noise_level():
    """The calibration's campaign: each leg's record is its own set's landing on the record's times, plus noise
    of the recorded series' model (white here, at its level); quasi-static tests and the body acceleration are
    the recordings'."""
    from lsdjax.data import noise_rms
    from lsdjax.fit import simulated_drops

    ds = load_dataset(BUNDLED)
    base = L.load_parameter_set(ROOT / "configs" / "paper.toml").parameters("mean")
    sets = {d: {n: float(getattr(L.load_parameter_set(ROOT / "configs" / "paper.toml").dampers[d], n)) for n in L.IDENTIFIED}
            for d in (1, 2, 3, 4)}
    sim = simulated_drops(ds, sets, base, seed=5)
    t = ds.drops()[0]
    s = sim.drops()[0]
    clean = L.Simulation(base.replace(damper=L.DamperParams(**sets[3]))).drop(
        t.drop_height_m, t_end_s=float(t.time_s[-1]), sample_rate_hz=t.sample_rate_hz)
    resid = s.stroke_m[3] - np.interp(t.time_s, clean["time_s"], clean["stroke_m"])
    assert np.std(resid) == pytest.approx(noise_rms(t.stroke_m[3]), rel=0.1)
    assert np.min(s.main_force_N[3]) < -1000
    np.testing.assert_array_equal(s.accel_m_s2, t.accel_m_s2)
    np.testing.assert_array_equal(sim.quasi_static()[0].force_N, ds.quasi_static()[0].force_N)
    again = simulated_drops(ds, sets, base, seed=5)
    np.testing.assert_array_equal(again.drops()[0].main_force_N[1], s.main_force_N[1])  # seeded: deterministic


def test_the_simulated_noise_has_the_recorded_channels_colour():
    """A coloured channel (AR(1), phi 0.9) gets coloured simulated noise of its model: the same rms and lag-one
    correlation as the recording's quiet part; without a model, white noise at the series' second-difference level."""
    from lsdjax.data import estimate_noise
    from lsdjax.fit._calibrate import series_noise

    rng = np.random.Generator(np.random.PCG64(3))
    e = rng.standard_normal(6000)
    x = np.zeros(6000)
    for i in range(1, 6000):
        x[i] = 0.9 * x[i - 1] + e[i]
    model = estimate_noise([x[:1500], x[3000:4500]])
    draw = series_noise(x, model, np.random.Generator(np.random.PCG64(4)))
    lag1 = lambda y: float(np.corrcoef(y[:-1], y[1:])[0, 1])  # noqa: E731
    assert draw.shape == x.shape
    assert np.std(draw) == pytest.approx(np.std(x), rel=0.15)
    assert lag1(draw) == pytest.approx(0.9, abs=0.03)
    white = series_noise(x, None, np.random.Generator(np.random.PCG64(4)))
    assert abs(lag1(white)) < 0.05 and np.std(white) < 0.5 * np.std(x)


def test_the_calibrations_noise_models_are_pooled_over_the_legs_and_white_on_white_records():
    """The bundled campaign's noise is white: its pooled free-fall models are white (order 0), at the levels
    truth.toml states within 5 %."""
    import tomllib

    from lsdjax.fit._calibrate import channel_noise_models

    models = channel_noise_models(load_dataset(BUNDLED))
    truth = tomllib.loads((BUNDLED / "truth.toml").read_text())["noise_rms"]
    assert set(models) == {"stroke_m", "main_force_N", "aux_force_N"}
    assert all(m.order == 0 for m in models.values()), {k: m.order for k, m in models.items()}
    assert models["stroke_m"].sigma == pytest.approx(truth["stroke_m"], rel=0.05)
    assert models["main_force_N"].sigma == pytest.approx(truth["force_N"], rel=0.05)


def test_the_bias_factors_are_pooled_only_where_the_dampers_agree_within_their_errors():
    from lsdjax.fit._calibrate import _homogeneous, _pool

    se = {1: 0.002, 2: 0.002, 3: 0.004}
    agree = {1: 0.988, 2: 0.990, 3: 0.985}
    assert _homogeneous(agree, se)
    mean, mean_se = _pool(agree, se)
    w = np.array([1 / 0.002**2, 1 / 0.002**2, 1 / 0.004**2])
    assert mean[3] == pytest.approx(np.dot(w, [0.988, 0.990, 0.985]) / w.sum(), rel=1e-12)
    assert mean_se[1] == pytest.approx(1 / np.sqrt(w.sum()), rel=1e-12) and set(mean) == {1, 2, 3}
    assert not _homogeneous({1: 0.988, 2: 0.950, 3: 0.985}, se)  # 19 errors apart: each damper keeps its own
    assert not _homogeneous({1: 0.99}, {1: 0.002}) and not _homogeneous(agree, {1: 0.002, 2: 0.0, 3: 0.004})
