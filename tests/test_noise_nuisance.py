"""The noise model from the quiet part of a record, and the transducer nuisances profiled with the physics."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lsdjax.data import (ChannelNoise, PrepError, estimate_noise, free_fall_end_s, free_fall_offsets, load_dataset,
                         long_run_covariance, remove_offsets, series_covariance)
from lsdjax.nuisance import Nuisances, nuisance_estimates, profile, whiten

from conftest import ROOT  # noqa: E402

FS = 5000.0


def coloured(rng, n, white=1.0, hum=1.5, drift=1.0, tau_s=0.05):
    """White noise + a 50 Hz hum of random phase + AR(1) drift of correlation time ``tau_s``."""
    t = np.arange(n) / FS
    x = white * rng.standard_normal(n) + hum * np.sin(2 * np.pi * 50 * t + rng.uniform(0, 2 * np.pi))
    phi = np.exp(-1 / FS / tau_s)
    e = drift * np.sqrt(1 - phi**2) * rng.standard_normal(n)
    d = np.zeros(n)
    d[0] = drift * rng.standard_normal()
    for i in range(1, n):
        d[i] = phi * d[i - 1] + e[i]
    return x + d


def test_white_noise_gives_a_white_model_at_its_level():
    rng = np.random.default_rng(1)
    sig = []
    for _ in range(20):
        m = estimate_noise([2.0 * rng.standard_normal(450), 2.0 * rng.standard_normal(700)])
        assert m.order <= 1
        sig.append(m.sigma)
    # 1150 samples: the rms scatters by 1/sqrt(2 n) ~ 2 %
    assert abs(np.mean(sig) / 2.0 - 1) < 0.02
    assert abs(m.colour - 1) < 0.1


def test_coloured_noise_is_whitened_to_unit_variance():
    """A model from two short free falls whitens a long record of the same noise to chi2/N ~ 1."""
    rng = np.random.default_rng(2)
    ratios = []
    for _ in range(8):
        m = estimate_noise([coloured(rng, 450), coloured(rng, 700)])
        assert m.order >= 2 and m.colour > 1.5  # the hum and the drift are seen
        w = m.whiten(coloured(rng, 2500))[m.order:]
        ratios.append(np.mean(w * w))
    # the naive white normalisation would give (total/innovation)^2, i.e. > 1.5
    assert 0.8 < np.median(ratios) < 1.25
    f = np.array([50.0, 400.0])
    psd = m.psd(f, FS)
    assert psd[0] > 10 * psd[1]  # the hum stands out of the modelled spectrum


def test_too_short_a_quiet_part_falls_back_to_the_white_level():
    rng = np.random.default_rng(3)
    rec = 0.5 * rng.standard_normal(3000) + np.sin(np.arange(3000) / 300)
    m = estimate_noise([rng.standard_normal(20)], fallback=rec)
    assert m.source == "second difference" and m.order == 0 and abs(m.sigma / 0.5 - 1) < 0.1
    with pytest.raises(PrepError, match="quiet samples"):
        estimate_noise([rng.standard_normal(20)])
    with pytest.raises(PrepError, match="NaN"):
        estimate_noise([np.array([1.0, np.nan] * 50)])


@pytest.mark.parametrize("offset_m", [0.0, 5e-4, -3e-4])
def test_free_fall_end_is_before_touchdown_whatever_the_zero(offset_m):
    rng = np.random.default_rng(4)
    t = np.arange(2500) / FS
    s = np.where(t > 0.1, 0.02 * (1 - np.exp(-(t - 0.1) / 0.02)), 0.0) + offset_m + 5e-5 * rng.standard_normal(t.size)
    end = free_fall_end_s(t, s)
    assert 0.09 < end < 0.1


def test_profiled_gain_and_offsets_are_recovered_within_their_standard_errors():
    """Coverage of the conditional standard errors over many noise draws (two tests, one gain)."""
    rng = np.random.default_rng(5)
    n = 1500
    t = np.arange(n) / FS
    model = np.stack([1e4 * np.sin(2 * np.pi * 7 * t) * np.exp(-5 * t), 2e4 * np.sin(2 * np.pi * 5 * t) * np.exp(-3 * t)])
    filt = np.zeros((2, 33))
    filt[:, 0] = 1 / 10.0
    hits_g = hits_o = 0
    trials = 200
    for _ in range(trials):
        meas = 1.03 * model + np.array([[25.0], [-12.0]]) + 10.0 * rng.standard_normal(model.shape)
        est = nuisance_estimates(model, meas, filt, np.ones(2), offset=True, gain=True)
        hits_g += abs(est["gain"][0] - 1.03) < 2 * est["gain_se"][0]
        hits_o += abs(est["offset"][0] - 25.0) < 2 * est["offset_se"][0]
    # 95 % nominal; 200 trials scatter by ~1.5 %
    assert 0.90 < hits_g / trials < 0.99
    assert 0.90 < hits_o / trials < 0.99


def test_long_run_covariance_is_the_bartlett_sum_of_lagged_products():
    rng = np.random.default_rng(3)
    g = rng.standard_normal((3, 40, 2))
    lag = 6
    brute = np.zeros((2, 2))
    for s in range(3):
        for l in range(-lag + 1, lag):
            for t in range(max(0, -l), min(40, 40 - l)):
                brute += (1 - abs(l) / lag) * np.outer(g[s, t], g[s, t + l])
    assert np.allclose(long_run_covariance(g, lag), brute, rtol=1e-12, atol=1e-12)
    assert np.allclose(long_run_covariance(g, 1), np.einsum("sti,stj->ij", g, g))  # bandwidth 1: the plain sum
    with pytest.raises(ValueError, match="shape"):
        long_run_covariance(np.zeros(5))


def test_series_covariance_counts_every_lag_within_a_series_and_none_between():
    rng = np.random.default_rng(4)
    g = rng.standard_normal((5, 30, 2))
    brute = sum(np.outer(g[s].sum(0), g[s].sum(0)) for s in range(5)) * 5 / 4
    assert np.allclose(series_covariance(g), brute, rtol=1e-12, atol=1e-12)
    # a score constant along each record (a drift as long as the record): every lag at full weight, n^2 times the plain
    # sum, where the Bartlett kernel of a quarter-record bandwidth gives about a quarter of that
    c = np.ones((4, 100, 1)) * rng.standard_normal((4, 1, 1))
    plain = float(np.sum(c**2))
    assert series_covariance(c)[0, 0] == pytest.approx(100 * plain * 4 / 3, rel=1e-12)
    assert long_run_covariance(c)[0, 0] < 0.3 * 100 * plain
    with pytest.raises(ValueError, match="at least 2"):
        series_covariance(np.zeros((1, 4)))
    with pytest.raises(ValueError, match="shape"):
        series_covariance(np.zeros(5))


def test_sandwich_errors_cover_a_slope_under_drift_the_plain_ones_miss():
    """A least-squares slope under white noise plus slow AR(1) drift: the Gauss-Newton error is far too
    narrow, the Newey-West sandwich (as the diagnosis's standard errors use it) near nominal."""
    rng = np.random.default_rng(8)
    n, series, trials = 1000, 6, 150
    x = np.linspace(-1.0, 1.0, n)
    hits_gn = hits_sw = 0
    for _ in range(trials):
        r = np.stack([coloured(rng, n, white=1.0, hum=0.0, drift=0.5, tau_s=0.02) for _ in range(series)])
        slope = np.sum(x * r) / (series * np.sum(x * x))  # the truth is 0
        res = r - slope * x
        a = series * np.sum(x * x)
        se_gn = np.sqrt(np.sum(res * res) / (series * n - 1) / a)
        se_sw = np.sqrt(max(long_run_covariance((x * res)[..., None])[0, 0], np.sum((x * res) ** 2)) / a**2)
        hits_gn += abs(slope) < 2 * se_gn
        hits_sw += abs(slope) < 2 * se_sw
    assert hits_gn / trials < 0.6
    assert hits_sw / trials > 0.85


def test_offset_errors_widen_with_drift_and_not_without():
    """The offsets' standard errors carry the long-run inflation of the residual: unchanged (to the
    inflation's floor of 1) for white noise, several times wider under drift slower than a filter sees."""
    rng = np.random.default_rng(9)
    n = 2000
    model = np.zeros((4, n))
    filt = np.zeros((4, 1))
    filt[:, 0] = 1.0
    white = nuisance_estimates(model, rng.standard_normal((4, n)), filt, np.ones(4), offset=True, gain=False)
    assert np.allclose(white["offset_se"], 1 / np.sqrt(n), rtol=0.1)
    drift = np.stack([coloured(rng, n, white=1.0, hum=0.0, drift=1.0, tau_s=0.05) for _ in range(4)])
    wide = nuisance_estimates(model, drift, filt, np.ones(4), offset=True, gain=False)
    assert np.all(wide["offset_se"] > 4 * np.sqrt(np.mean(drift.var(axis=1)) / n))


def test_profiling_is_the_same_in_numpy_and_jax_and_differentiable():
    rng = np.random.default_rng(6)
    n = 400
    t = np.arange(n) / FS
    meas = 0.98 * np.sin(2 * np.pi * 9 * t)[None, None] + 0.2 + 0.01 * rng.standard_normal((2, 3, n))
    filt = np.zeros((2, 3, 33))
    filt[..., 0], filt[..., 1] = 100.0, -50.0

    def r_of(a, xp):
        model = a * xp.sin(2 * np.pi * 9 * xp.asarray(t))[None, None] * xp.ones((2, 3, 1))
        return profile(model, xp.asarray(meas), xp.asarray(filt), xp.ones((2, 3)), offset=True, gain=True, xp=xp)

    r_np, g_np, o_np = r_of(1.0, np)
    r_j, g_j, o_j = r_of(jnp.asarray(1.0), jnp)
    np.testing.assert_allclose(np.asarray(r_j), r_np, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(np.asarray(g_j), g_np, rtol=1e-12)
    assert abs(float(g_np[0, 0]) - 0.98) < 0.01 and abs(float(o_np[0, 0]) - 0.2) < 0.01
    # the gain absorbs the model's amplitude: the profiled residual does not depend on it
    grad = jax.grad(lambda a: jnp.sum(r_of(a, jnp)[0] ** 2))(jnp.asarray(1.3))
    assert np.isfinite(float(grad)) and abs(float(grad)) < 1e-6
    # a missing series (weight 0) gives a zero residual and does not move the gain
    w = np.ones((2, 3))
    w[1, 2] = 0.0
    model = np.sin(2 * np.pi * 9 * t)[None, None] * np.ones((2, 3, 1))
    r, g, _ = profile(model, meas, filt, w, offset=True, gain=True)
    assert np.all(r[1, 2] == 0.0)


def test_whiten_matches_the_channel_noise_filter():
    rng = np.random.default_rng(7)
    m = estimate_noise([coloured(rng, 700)])
    x = rng.standard_normal((3, 800))
    np.testing.assert_allclose(whiten(x, np.tile(m.filter(), (3, 1))), m.whiten(x), rtol=1e-12, atol=1e-12)


def test_traced_whitening_is_the_numpy_filter_for_every_tap():
    """The traced whitening (one grouped convolution) against the host-side sum of shifted copies, for
    full 33-tap filters on legs' series ``(tests, legs, n)`` and the body's ``(tests, n)``, jitted and
    with its forward-mode derivative."""
    rng = np.random.default_rng(8)
    for shape in ((2, 4, 300), (2, 300)):
        x = rng.standard_normal(shape)
        filt = rng.standard_normal(shape[:-1] + (33,))
        want = whiten(x, filt)
        got = jax.jit(lambda a, f: whiten(a, f, jnp))(jnp.asarray(x), jnp.asarray(filt))
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12, atol=1e-12)
        d = jax.jacfwd(lambda s: whiten(s * jnp.asarray(x), jnp.asarray(filt), jnp))(2.0)
        np.testing.assert_allclose(np.asarray(d), want, rtol=1e-12, atol=1e-12)  # linear in x: the derivative is W x
    # a filter shorter than the record's first samples: the samples before the start count as zero
    x = rng.standard_normal((1, 5))
    f = rng.standard_normal((1, 33))
    np.testing.assert_allclose(np.asarray(whiten(jnp.asarray(x), jnp.asarray(f), jnp)), whiten(x, f), rtol=1e-12, atol=1e-12)


def test_white_and_coloured_records_give_one_problem_shape():
    """The diagnosis's stacked records keep every whitening tap, so a campaign with white noise and one
    whose hum needs a long filter have arrays of one shape: the compiled residuals serve both."""
    from lsdjax.data import MAX_ORDER
    from lsdjax.diagnose._problem import drop_records

    ds = load_dataset(ROOT / "data" / "synthetic-campaign")
    rng = np.random.default_rng(9)
    tests = []
    for t in ds.tests:
        if t.kind == "drop":
            t = dataclasses.replace(t, main_force_N={k: v + 10 * coloured(rng, len(v)) for k, v in t.main_force_N.items()})
        tests.append(t)
    hum = dataclasses.replace(ds, tests=tuple(tests))
    white, col = drop_records(ds, [1, 2, 3, 4]), drop_records(hum, [1, 2, 3, 4])
    assert max(m.order for m in white.noise.values()) == 0 and max(m.order for m in col.noise.values()) > 2
    for ch in white.filters:
        assert white.filters[ch].shape == col.filters[ch].shape and white.filters[ch].shape[-1] == MAX_ORDER + 1, ch


def test_nuisances_describe_what_is_profiled():
    assert "gain" in Nuisances().describe() and "offset" in Nuisances().describe()
    assert Nuisances.none().describe() == "no transducer nuisances"
    assert not Nuisances(gains=()).gain_on("main_force_N")


@pytest.fixture(scope="module")
def bundled():
    from pathlib import Path

    return load_dataset(Path(__file__).resolve().parents[1] / "data" / "synthetic-campaign")


def test_free_fall_offsets_recover_added_zeros(bundled):
    """Known zeros added to the bundled campaign come back within three standard errors."""
    added = {"stroke_m": 4e-4, "main_force_N": 150.0, "aux_force_N": -80.0, "accel_m_s2": 0.7}
    tests = []
    for t in bundled.tests:
        if t.kind == "drop":
            t = dataclasses.replace(
                t, stroke_m={k: v + added["stroke_m"] for k, v in t.stroke_m.items()},
                main_force_N={k: v + added["main_force_N"] for k, v in t.main_force_N.items()},
                aux_force_N={k: v + added["aux_force_N"] for k, v in t.aux_force_N.items()},
                accel_m_s2=t.accel_m_s2 + added["accel_m_s2"])
        tests.append(t)
    shifted = dataclasses.replace(bundled, tests=tuple(tests))
    found = free_fall_offsets(shifted, 9.81)
    assert len(found) == 2 * (3 * 4 + 1)
    for o in found:
        assert abs(o.value - added[o.channel]) < 3 * o.std_error + 1e-12, o
        assert o.n_samples > 300
    zeroed = remove_offsets(shifted, found)
    again = {(o.test, o.channel, o.leg): o.value for o in free_fall_offsets(zeroed, 9.81)}
    assert max(abs(v) for k, v in again.items()) < 1e-9
    # the bundled campaign itself was recorded zeroed: its offsets are noise
    base = free_fall_offsets(bundled, 9.81)
    assert sum(o.significant for o in base) <= 1


def test_one_legs_records_weigh_only_its_series(bundled):
    """A fit to one damper's drops: the same arrays (the same compiled programs), every other series weighted 0."""
    from lsdjax.diagnose._problem import drop_records

    records = drop_records(bundled, [1, 2, 3, 4])
    one = records.one_leg(3)
    assert one.legs == records.legs and one.conditions == records.conditions
    for ch in ("stroke_m", "main_force_N", "aux_force_N"):
        assert one.measured[ch] is records.measured[ch] and one.filters[ch] is records.filters[ch]
        assert np.array_equal(one.weight[ch][:, 2], records.weight[ch][:, 2]) and np.all(records.weight[ch][:, 2] > 0)
        assert np.all(np.delete(one.weight[ch], 2, axis=1) == 0)
    assert np.all(records.weight["accel_m_s2"] > 0) and np.all(one.weight["accel_m_s2"] == 0)
    assert one.n_residuals == 3 * len(records.conditions) * len(records.time_s)


def test_channel_noise_round_trips_to_a_dict():
    m = ChannelNoise(sigma=2.0, ar=(1.0, -0.5), total_rms=2.3, n_quiet=900)
    d = m.to_dict()
    assert d["order"] == 1 and d["colour"] == pytest.approx((2.3 / 2.0) ** 2)


def test_the_scale_factor_of_two_conditions_is_their_difference_in_joint_errors():
    from lsdjax.diagnose._select import scale_factor

    assert scale_factor([1.0, 4.0], [1.0, 2.0]) == pytest.approx(3.0 / np.sqrt(5.0), rel=1e-12)
    assert scale_factor([2.0, 2.0, 2.0], [1.0, 3.0, 0.5]) == 0.0
    # measurements scattered as their errors say: the factor is about 1 on average (chi-square of n - 1 degrees)
    rng = np.random.default_rng(2)
    e = np.array([0.5, 1.0, 2.0, 1.5])
    f2 = [scale_factor(rng.normal(0.0, e), e) ** 2 for _ in range(4000)]
    assert abs(np.mean(f2) - 1.0) < 0.06


class _Layout:
    """Two parameters: a Cd scale in [0.8, 1.25] (log) and a rate in [0, 200] (linear)."""

    def bounds(self, i):
        return (0.8, 1.25, True) if i == 0 else (0.0, 200.0, False)

    def starts_of(self, theta, names):
        return {"theta": list(theta)}


class _Records:
    """Stands for DropRecords: a subset or one leg is only its key (condition, damper or None)."""

    def __init__(self, legs, key=None):
        self.legs, self.key = legs, key

    def subset(self, conds):
        return _Records(self.legs, (conds[0], None))

    def one_leg(self, leg):
        return _Records(self.legs, (self.key[0], leg))


def _fit(theta, failed=False):
    from lsdjax.diagnose import _select as S

    return S.MemberFit("x", ("x",), 1, np.zeros(2), np.asarray(theta, dtype=float), 0.0, True, failed, 1, np.zeros(1))


def _stub_units(monkeypatch, errors, leg_values=None):
    """standard_errors, make_data and fit_members stubbed (they integrate the model): each unit's errors are
    ``errors[key]``, a leg unit's fitted rate ``leg_values[key]`` (None: its fit failed).  Returns the calls made:
    each refit's list of units, and ``("errors", unit)`` for each unit's standard errors."""
    from lsdjax.diagnose import _select as S

    calls = []

    def standard_errors(layout, fit, data, rec, width):
        calls.append(("errors", data))
        return errors[data], 1.0, 0

    monkeypatch.setattr(S, "standard_errors", standard_errors)
    monkeypatch.setattr(S.P, "make_data", lambda rec, params, carries: rec.key)

    def fit_members(layout, members, datas, **kw):
        calls.append(datas)
        return [_fit([1.0, leg_values[d] or 0.0], failed=leg_values[d] is None) for d in datas]

    monkeypatch.setattr(S, "fit_members", fit_members)
    return calls


def test_unit_scale_factors_of_the_conditions_where_one_damper(monkeypatch):
    """One damper: the units are the conditions, each fit against its own errors; a failed fit or a value at a
    bound leaves fewer than two units, so no factor."""
    from lsdjax.diagnose import _select as S

    errors = {(1, None): {0: 0.01, 1: 2.0}, (2, None): {0: 0.02, 1: 0.5}}
    calls = _stub_units(monkeypatch, errors)
    out = S.unit_scale_factors(_Layout(), {1: _fit([1.0, 100.0]), 2: _fit([1.0, 148.0])}, _Records([1]), {}, 2)
    assert calls == [("errors", (1, None)), ("errors", (2, None))]  # one damper: nothing refitted
    assert out[0]["factor"] == 0.0
    assert out[1]["units"] == [(1, None), (2, None)] and out[1]["left_out"] == []
    assert out[1]["values"] == [100.0, 148.0] and out[1]["errors"] == [2.0, 0.5]
    assert out[1]["factor"] == pytest.approx(48.0 / np.hypot(2.0, 0.5))
    assert S.unit_scale_factors(_Layout(), {1: _fit([1.0, 100.0]), 2: _fit([1.0, 148.0], failed=True)}, _Records([1]), {}, 2) == {}
    out = S.unit_scale_factors(_Layout(), {1: _fit([1.0, 100.0]), 2: _fit([1.0, 199.9])}, _Records([1]), {}, 2)
    assert 1 not in out and 0 in out  # 199.9 is within 0.25 % of the range from the bound 200


def test_unit_scale_factors_refit_each_condition_and_damper(monkeypatch):
    """Two dampers, two conditions: four units refitted; one at a bound is left out and named; with fewer than
    three usable units the conditions stand; a member carrying the quasi-static tests keeps the conditions."""
    from lsdjax.diagnose import _select as S

    errors = {(1, None): {1: 2.0}, (2, None): {1: 0.5}, (1, 1): {1: 1.0}, (1, 2): {1: 1.0}, (2, 1): {1: 2.0}, (2, 2): {1: 1.0}}
    values = {(1, 1): 100.0, (1, 2): 104.0, (2, 1): 96.0, (2, 2): 199.9}
    conds = {1: _fit([1.0, 100.0]), 2: _fit([1.0, 148.0])}
    calls = _stub_units(monkeypatch, errors, values)
    out = S.unit_scale_factors(_Layout(), conds, _Records([1, 2]), {}, 2)
    # the four units refitted, each one's errors; the conditions' errors not computed: every parameter has 3 units
    assert calls == [[(1, 1), (1, 2), (2, 1), (2, 2)]] + [("errors", k) for k in ((1, 1), (1, 2), (2, 1), (2, 2))]
    assert out[1]["units"] == [(1, 1), (1, 2), (2, 1)] and out[1]["left_out"] == [(2, 2)]
    assert out[1]["factor"] == pytest.approx(S.scale_factor([100.0, 104.0, 96.0], [1.0, 1.0, 2.0]), rel=1e-12)
    values[(1, 2)] = None  # a failed unit: two usable left, the conditions stand
    calls.clear()
    out = S.unit_scale_factors(_Layout(), conds, _Records([1, 2]), {}, 2)
    assert out[1]["units"] == [(1, None), (2, None)] and ("errors", (1, None)) in calls

    class Carry:
        candidate = "x"  # the member's own candidate carries the quasi-static tests: every damper shares them

    calls.clear()
    out = S.unit_scale_factors(_Layout(), conds, _Records([1, 2]), {}, 2, carries=[Carry()])
    assert calls == [("errors", (1, None)), ("errors", (2, None))] and out[1]["units"] == [(1, None), (2, None)]


def test_the_units_note_names_every_unit_the_left_out_and_the_factor():
    from lsdjax.diagnose._run import Note

    row = {"units": [(1, 1), (1, 2), (2, 1)], "values": [100.0, 104.2, 96.0], "errors": [1.0, 1.1, 2.0], "factor": 2.31,
           "left_out": [(2, 2)]}
    text = str(Note("name", "units_disagree", {"widened": {"air_release.rate_per_s": row}}))
    assert "each drop condition and damper alone" in text
    assert "104.2 +- 1.1 (c1 d2)" in text and "96 +- 2 (c2 d1)" in text
    assert "left out at a bound: c2 d2" in text and "scale factor 2.31 over 3 fits" in text
    row = dict(row, units=[(1, None), (2, None)], values=[100.0, 104.2], errors=[1.0, 1.1], left_out=[])
    text = str(Note("name", "units_disagree", {"widened": {"air_release.rate_per_s": row}}))
    assert "each drop condition alone" in text and "(c2)" in text and "left out" not in text
