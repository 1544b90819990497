"""Signal preparation: Savitzky-Golay stroke/velocity and the RRMS measure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lsdjax.data import (
    PrepError,
    ResidualRow,
    format_residual_table,
    residual_table,
    rrms,
    savgol_stroke_velocity,
)

RATE = 5000.0
H = 1.0 / RATE
M = 15  # half-window of the paper's window of 31


def sg_bias(f_hz: float, m: int = M, h: float = H) -> float:
    """Leading-order relative attenuation of the SG (order 1-2) derivative of a
    sinusoid: (2 pi f h)^2 (3 m^2 + 3 m - 1) / 30 (see the docstring)."""
    return (2 * math.pi * f_hz * h) ** 2 * (3 * m * m + 3 * m - 1) / 30


# ------------------------------------------------------------------ savgol


def test_derivative_of_sine_plus_quadratic():
    """s = A sin(2 pi f t) + B t^2 at 5 kHz, window 31, order 2.

    The quadratic part is differentiated exactly; on the sine the interior
    error is the filter's bias, 0.378 % of A*omega at 10 Hz (sg_bias).  We
    allow 0.40 % of A*omega in the interior (bias plus higher-order terms)
    and 1.5 % in the edge half-windows (mode='interp' fits one polynomial to
    the whole edge window, so the edge samples are off-centre).
    """
    f, A, B = 10.0, 0.05, 0.8
    t = np.arange(1000) * H
    w = 2 * math.pi * f
    s = A * np.sin(w * t) + B * t**2
    ds = A * w * np.cos(w * t) + 2 * B * t
    smooth, v = savgol_stroke_velocity(t, s)
    assert smooth.shape == v.shape == s.shape and v.dtype == np.float64
    err = np.abs(v - ds) / (A * w)
    interior = err[M:-M].max()
    assert sg_bias(f) == pytest.approx(0.00378, abs=1e-5)
    assert interior <= 0.0040
    assert interior == pytest.approx(sg_bias(f), rel=0.01)  # the error *is* the predicted bias
    assert err[:M].max() <= 0.015 and err[-M:].max() <= 0.015
    # Smoothing a signal that is already smooth changes it very little.
    assert np.abs(smooth - s)[M:-M].max() <= 1e-5 * A
    assert np.abs(smooth - s).max() <= 1e-3 * A


def test_quadratic_is_exact_everywhere_including_edges():
    t = 0.3 + np.arange(200) * H
    s = 0.01 - 0.2 * t + 3.0 * t**2
    smooth, v = savgol_stroke_velocity(t, s)
    np.testing.assert_allclose(smooth, s, rtol=0, atol=1e-12)
    np.testing.assert_allclose(v, -0.2 + 6.0 * t, rtol=0, atol=1e-8)


def test_edges_are_the_fit_to_the_edge_window():
    """mode='interp': the first/last window//2 samples take the polynomial
    fitted to the first/last `window` samples (documented behaviour)."""
    rng = np.random.default_rng(3)
    t = np.arange(120) * H
    s = np.cumsum(rng.standard_normal(120)) * 1e-4
    smooth, v = savgol_stroke_velocity(t, s, window=21, polyorder=2)
    for sl, idx in ((slice(0, 21), slice(0, 10)), (slice(-21, None), slice(-10, None))):
        x = t[sl] - t[sl][0]
        p = np.polynomial.Polynomial.fit(x, s[sl], 2).convert()
        xe = t[idx] - t[sl][0]
        np.testing.assert_allclose(smooth[idx], p(xe), rtol=0, atol=1e-12)
        np.testing.assert_allclose(v[idx], p.deriv()(xe), rtol=0, atol=1e-7)


def test_window_choice_trades_bias_for_noise():
    """Wider windows attenuate more (bias ~ m^2) and suppress noise more
    (derivative noise std = sigma / (h sqrt(sum k^2)))."""
    t = np.arange(20000) * H
    sigma = 1e-5
    noise = np.random.default_rng(0).standard_normal(t.size) * sigma
    f, A = 20.0, 0.05
    w = 2 * math.pi * f
    sine = A * np.sin(w * t)
    stds, biases = [], []
    for window in (11, 31, 51):
        m = window // 2
        _, vn = savgol_stroke_velocity(t, noise, window=window)
        expected = sigma / (H * math.sqrt(m * (m + 1) * (2 * m + 1) / 3))
        assert vn[m:-m].std() == pytest.approx(expected, rel=0.05)
        _, vs = savgol_stroke_velocity(t, sine, window=window)
        bias = np.abs(vs - A * w * np.cos(w * t))[m:-m].max() / (A * w)
        assert bias == pytest.approx(sg_bias(f, m), rel=0.05)
        stds.append(vn[m:-m].std())
        biases.append(bias)
    assert stds[0] > stds[1] > stds[2]
    assert biases[0] < biases[1] < biases[2]


def test_velocity_uses_seconds():
    t = np.arange(100) * 1e-3  # 1 kHz
    _, v = savgol_stroke_velocity(t, 2.5 * t, window=11)
    np.testing.assert_allclose(v, 2.5, rtol=1e-9)


def test_small_jitter_is_accepted_large_is_refused():
    t = np.arange(100) * H
    t2 = t.copy()
    t2[50] += 0.005 * H
    savgol_stroke_velocity(t2, np.sin(t2))
    t2[50] += 0.02 * H
    with pytest.raises(PrepError, match="not uniformly sampled"):
        savgol_stroke_velocity(t2, np.sin(t2))


@pytest.mark.parametrize(
    "kwargs, t, s, match",
    [
        ({"window": 30}, None, None, "odd"),
        ({"window": 3, "polyorder": 3}, None, None, "larger than polyorder"),
        ({"window": 101}, None, None, "longer than the signal"),
        ({"polyorder": 0, "window": 5}, None, None, ">= 1"),
        ({"window": 31.0}, None, None, "integer"),
        ({}, np.arange(100.0)[::-1], None, "strictly increasing"),
        ({}, None, np.zeros(99), "differ in length"),
        ({}, None, np.full(100, np.nan), "finite"),
        ({}, np.zeros((100, 1)), np.zeros((100, 1)), "1-D"),
        ({}, None, ["a"] * 100, "numeric"),
    ],
)
def test_savgol_refusals(kwargs, t, s, match):
    t = np.arange(100) * H if t is None else t
    s = np.zeros(100) if s is None else s
    with pytest.raises(PrepError, match=match) as info:
        savgol_stroke_velocity(t, s, **kwargs)
    assert isinstance(info.value, ValueError)


# ------------------------------------------------------------------ rrms


def test_rrms_known_values():
    x = np.random.default_rng(1).standard_normal(1000) * 3e4
    assert rrms(x, x) == 0.0
    assert rrms(2 * x, x) == 1.0
    assert rrms(np.zeros_like(x), x) == 1.0
    assert rrms(-x, x) == 2.0
    assert rrms([4.0, 4.0], [3.0, 4.0]) == pytest.approx(0.2, rel=1e-15)  # sqrt(1 / 25)
    assert rrms([1.0, 2.0, 3.0], [1.0, 2.0, 2.0]) == pytest.approx(math.sqrt(1 / 9), rel=1e-15)


def test_rrms_is_scale_free_and_does_not_overflow():
    rng = np.random.default_rng(2)
    e = rng.standard_normal(50)
    m = e + 0.1 * rng.standard_normal(50)
    r = rrms(m, e)
    assert rrms(m * 2.0**40, e * 2.0**40) == r
    assert rrms(m * 1e300, e * 1e300) == pytest.approx(r, rel=1e-14)
    assert rrms(m * 1e-300, e * 1e-300) == pytest.approx(r, rel=1e-14)
    assert rrms(m.reshape(5, 10), e.reshape(5, 10)) == r


@pytest.mark.parametrize(
    "model, measured, match",
    [
        (np.zeros(3), np.ones(4), "shape"),
        (np.zeros(0), np.zeros(0), "empty"),
        (np.ones(3), np.zeros(3), "all zeros"),
        (np.array([1.0, np.nan]), np.ones(2), "finite"),
        (np.ones(2), np.array([np.inf, 1.0]), "finite"),
    ],
)
def test_rrms_refusals(model, measured, match):
    with pytest.raises(PrepError, match=match):
        rrms(model, measured)


def test_residual_table():
    e = np.array([3.0, 4.0])
    pairs = {
        ("drop-c1", "stroke_m_1"): (np.array([4.0, 4.0]), e),
        ("qs-d1", "force_N"): (e, e),
    }
    rows = residual_table(pairs)
    assert rows == [
        ResidualRow("drop-c1", "stroke_m_1", pytest.approx(0.2), pytest.approx(math.sqrt(0.5)), 2),
        ResidualRow("qs-d1", "force_N", 0.0, 0.0, 2),
    ]
    assert residual_table(list(pairs.items())) == rows
    text = format_residual_table(rows)
    lines = text.strip().splitlines()
    assert lines[0] == "| test | channel | RRMS (%) | RMS residual | n |"
    assert lines[2] == "| drop-c1 | stroke_m_1 | 20.00 | 0.7071 | 2 |"
    assert lines[3] == "| qs-d1 | force_N | 0.00 | 0 | 2 |"
    with pytest.raises(PrepError, match="test 'qs-d1', channel 'force_N'"):
        residual_table({("qs-d1", "force_N"): (np.ones(2), np.ones(3))})
