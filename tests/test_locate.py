"""Tests of lsdjax.diagnose._locate: noise floor, drop phases, mismatch location, outputs.

The pieces live in _noise, _phases, _spectra, _statistics, _prose and _figures; the tests reach
them through _locate's re-exports, as the rest of the package does, and check that the pieces
import one way only.

All signals are synthetic and small (0.5 s drops at 5 kHz, 380 s quasi-static cycles at
30 Hz); the whole module runs in a few seconds and needs no JAX.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from lsdjax.diagnose import _locate as L

FS = 5000.0
NOISE = {"stroke_m": 5e-5, "main_force_N": 10.0, "aux_force_N": 10.0, "accel_m_s2": 0.5, "qs_force_N": 5.0}
DROPS = {1: dict(td=0.09, tm=0.25, amp=0.025), 2: dict(td=0.14, tm=0.30, amp=0.032)}


def stroke_shape(t, td, tm, amp, end_frac=2.0 / 3.0, a=10.0, w=21.0):
    """Zero, a half-sine rising to ``amp`` at ``tm``, then a damped return to ``end_frac*amp``
    with a small rebound (continuous slope at the maximum)."""
    tau = t - td
    T = tm - td
    end = end_frac * amp
    s = np.zeros_like(t)
    up = (t >= td) & (t < tm)
    s[up] = amp * np.sin(0.5 * np.pi * tau[up] / T)
    dn = t >= tm
    u = t[dn] - tm
    s[dn] = end + (amp - end) * np.exp(-a * u) * (np.cos(w * u) + (a / w) * np.sin(w * u))
    return s


def drop_model(cond, legs=(1, 2, 3, 4)):
    """Smooth model signals of one drop: per-leg stroke/main/aux force, body acceleration, states."""
    p = DROPS[cond]
    t = np.arange(0.0, 0.5, 1.0 / FS)
    out = {"time_s": t, "legs": {}}
    fmean = np.zeros_like(t)
    for k in legs:
        s = stroke_shape(t, p["td"], p["tm"], p["amp"] * (1.0 + 0.02 * (k - 2.5)))
        v = np.gradient(s, t)
        f = -(1.2e5 * s + 3.0e3 * v)
        out["legs"][k] = {"stroke_m": s, "main_force_N": f, "aux_force_N": -0.75 * f, "velocity_m_s": v}
        fmean += f / len(legs)
    out["accel_m_s2"] = -9.81 - 4.0 * fmean / 1000.0
    return out


def qs_model(damper):
    t = np.arange(0.0, 380.0, 1.0 / 30.0)
    s = 0.038 * (1.0 - np.abs(t - 190.0) / 190.0)
    v = np.gradient(s, t)
    f = -(4.0e4 * s + 150.0 * np.sign(v) * (1.0 - np.exp(-s / 0.002))) * (1.0 + 0.01 * damper)
    return t, s, v, f


def make_residuals(rng, inject=None, conds=(1, 2), dampers=(1, 2, 3, 4)):
    """ChannelResiduals with measured = model + white noise (+ ``inject(test, channel, damper, t)``)."""
    out = []
    phases = {}
    for c in conds:
        m = drop_model(c)
        t = m["time_s"]
        test = f"drop-c{c}"
        meas_strokes, meas_forces = [], []

        def add(channel, damper, model, states):
            meas = model + NOISE[channel] * rng.standard_normal(t.size)
            if inject is not None:
                meas = meas + inject(test, channel, damper, t)
            out.append(L.ChannelResidual(test, "drop", c, damper, channel, t, meas, model, states))
            return meas

        for k, leg in m["legs"].items():
            st = {"stroke_m": leg["stroke_m"], "velocity_m_s": leg["velocity_m_s"], "main_force_N": leg["main_force_N"]}
            meas_strokes.append(add("stroke_m", k, leg["stroke_m"], st))
            meas_forces.append(add("main_force_N", k, leg["main_force_N"], st))
            add("aux_force_N", k, leg["aux_force_N"], st)
        first = m["legs"][1]
        add("accel_m_s2", None, m["accel_m_s2"], {"stroke_m": first["stroke_m"], "main_force_N": first["main_force_N"]})
        phases[test] = L.detect_phases(t, np.array(meas_strokes), np.array(meas_forces))
    for d in dampers:
        t, s, v, f = qs_model(d)
        meas = f + NOISE["qs_force_N"] * rng.standard_normal(t.size)
        test = f"qs-d{d}"
        if inject is not None:
            meas = meas + inject(test, "qs_force_N", d, t)
        out.append(L.ChannelResidual(test, "quasi_static", None, d, "qs_force_N", t, meas, f, {"stroke_m": s, "velocity_m_s": v}))
        phases[test] = L.detect_quasi_static_phases(t, s)
    return out, phases


def accel_injection(test, channel, damper, t):
    """A 25 Hz damped sinusoid in the body acceleration during the compression phase of each drop."""
    if channel != "accel_m_s2":
        return 0.0
    c = int(test[-1])
    t0, t1 = DROPS[c]["td"] + 0.035, DROPS[c]["tm"]
    u = t - t0
    on = (t >= t0) & (t < t1)
    return np.where(on, 8.0 * np.exp(-u / 0.05) * np.sin(2 * np.pi * 25.0 * u), 0.0)


# --------------------------------------------------------------------------
# noise floor
# --------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_rms_recovers_white_noise_on_smooth_signal(seed):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0, 10_000)
    signal = 3.0 * np.exp(-t) * np.sin(2 * np.pi * 5.0 * t)
    x = signal + 0.05 * rng.standard_normal(t.size)
    assert L.noise_rms(x) == pytest.approx(0.05, rel=0.05)
    # a sharp transient (a step and a 2-sample spike) barely moves the MAD estimate
    y = x + 2.0 * (t > 1.0)
    y[3000:3002] += 5.0
    assert L.noise_rms(y) == pytest.approx(0.05, rel=0.05)
    # whereas the naive std of the differences is ruined by it
    assert np.std(np.diff(y, 2)) / math.sqrt(6) > 1.2 * 0.05


def test_noise_rms_edge_cases():
    assert L.noise_rms(np.linspace(0, 1, 50)) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError):
        L.noise_rms([1.0, 2.0, 3.0])
    with pytest.raises(ValueError):
        L.noise_rms([1.0, np.nan, 2.0, 3.0, 4.0])


# --------------------------------------------------------------------------
# phases
# --------------------------------------------------------------------------


def test_detect_phases_synthetic_drop():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 0.5, 1.0 / FS)
    td, tm = 0.09, 0.22
    s = stroke_shape(t, td, tm, 0.030, end_frac=2.0 / 3.0) + 5e-5 * rng.standard_normal(t.size)
    ph = L.detect_phases(t, s)
    assert [p.name for p in ph] == list(L.PHASE_NAMES)
    assert ph[0].t0_s == t[0] and ph[-1].t1_s == t[-1]
    for a, b in zip(ph[:-1], ph[1:]):
        assert a.t1_s == b.t0_s and a.t0_s <= a.t1_s
    byname = {p.name: p for p in ph}
    assert abs(byname["free_fall"].t1_s - td) < 0.002
    assert abs(byname["compression"].t1_s - tm) < 0.002
    assert byname["impact"].t1_s == pytest.approx(td + 0.030, abs=0.002)
    # the rebound ends at the stroke minimum of the damped return: tm + pi/w with the shape's w = 21
    assert abs(byname["rebound"].t1_s - (tm + math.pi / 21.0)) < 0.010
    # averaged over legs as a 2-D array too
    ph2 = L.detect_phases(t, np.vstack([s, s + 5e-5 * rng.standard_normal(t.size)]))
    assert abs(ph2[1].t0_s - td) < 0.002


def test_detect_phases_force_valley_ends_impact():
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 0.5, 1.0 / FS)
    td, tm = 0.09, 0.22
    s = stroke_shape(t, td, tm, 0.030)
    f = -(1.0e5 * s) - 1500.0 * np.exp(-0.5 * ((t - td - 0.002) / 0.001) ** 2)
    f = f + 10.0 * rng.standard_normal(t.size)
    ph = {p.name: p for p in L.detect_phases(t, s + 5e-5 * rng.standard_normal(t.size), f)}
    # the valley bottoms out 2 ms after touchdown and recovers within ~3 ms more
    assert td + 0.003 < ph["impact"].t1_s < td + 0.010


def test_detect_phases_without_touchdown_raises():
    t = np.arange(0.0, 0.5, 1.0 / FS)
    with pytest.raises(ValueError, match="no touchdown"):
        L.detect_phases(t, 5e-5 * np.random.default_rng(0).standard_normal(t.size))


# --------------------------------------------------------------------------
# locate
# --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def injected():
    res, phases = make_residuals(np.random.default_rng(10), inject=accel_injection)
    return res, phases, L.locate(res, phases)


@pytest.fixture(scope="module")
def null():
    res, phases = make_residuals(np.random.default_rng(11))
    return res, phases, L.locate(res, phases)


def test_locate_finds_injected_acceleration_oscillation(injected):
    _, phases, loc = injected
    for c in (1, 2):
        f = loc.channel(f"drop-c{c}", "accel_m_s2", None)
        assert f.significant and f.excess > 2.0
        assert abs(f.spectrum.peak_hz - 25.0) < 1.0
        assert f.spectrum.significant and f.spectrum.band_lo_hz < 25.0 < f.spectrum.band_hi_hz
        assert f.dominant_phase == "compression"
        assert f.phase("compression").excess_energy_fraction > 0.8
        # the injection window lies inside the detected compression phase
        comp = {p.name: p for p in phases[f"drop-c{c}"]}["compression"]
        assert comp.t0_s <= DROPS[c]["td"] + 0.035 and comp.t1_s >= DROPS[c]["tm"] - 0.002
    # every other channel is at the noise floor
    others = [c for c in loc.channels if c.channel != "accel_m_s2"]
    assert others and all(c.excess < 1.2 for c in others)
    assert loc.patterns["drop_channels"] == "acceleration only"
    assert loc.patterns["scope"] == "drops only"
    assert loc.patterns["leading"] == "acceleration"
    head = loc.findings[0]
    assert head.startswith("drop-c")
    assert "accel_m_s2 (body)" in head and "compression phase" in head and "Hz" in head
    assert "acceleration only" in head and "drops-only" in head and "not in the quasi-static tests" in head
    assert "found in all drops" in head
    assert "no mismatch located" not in " ".join(loc.findings)
    assert "noise floor" in loc.findings[-1]


def test_locate_null_case_reports_no_mismatch(null):
    _, _, loc = null
    assert not loc.significant
    assert all(0.85 < c.excess < 1.15 for c in loc.channels)
    assert all(not c.spectrum.significant for c in loc.channels)
    assert len(loc.findings) == 1
    assert loc.findings[0].endswith("no mismatch located")
    assert loc.findings[0].startswith("all residuals within 1.")
    assert loc.patterns == {}


def test_locate_velocity_proportional_residual_in_compression():
    rng = np.random.default_rng(12)
    m = drop_model(1)
    t = m["time_s"]
    leg = m["legs"][1]
    v = leg["velocity_m_s"]
    states = {"velocity_m_s": v, "stroke_m": leg["stroke_m"]}
    model = leg["main_force_N"]
    meas = model + 10.0 * rng.standard_normal(t.size) - 600.0 * np.maximum(v, 0.0)  # missing compression damping
    noise_only = leg["stroke_m"] + 5e-5 * rng.standard_normal(t.size)
    res = [
        L.ChannelResidual("drop-c1", "drop", 1, 1, "main_force_N", t, meas, model, states),
        L.ChannelResidual("drop-c1", "drop", 1, 1, "stroke_m", t, noise_only, leg["stroke_m"], states),
    ]
    phases = {"drop-c1": L.detect_phases(t, noise_only)}
    loc = L.locate(res, phases)
    f = loc.channel("drop-c1", "main_force_N", 1)
    assert f.significant
    st = f.state("velocity_m_s")
    assert st.corr < -0.5  # measured more compressive than the model, growing with velocity
    assert st.compression_corr < -0.5
    assert st.compression_excess > 3.0 * st.extension_excess and st.extension_excess < 1.3
    assert st.top_bin == len(st.bins) - 1 and st.top.lo > 0  # largest in the fastest-compression bin
    e = np.array([b.rms**2 * b.n for b in st.bins])
    comp_bins = np.array([b.lo > 0 for b in st.bins])
    assert e[comp_bins].sum() > 0.9 * e.sum()
    assert f.dominant_phase in ("impact", "compression")
    assert loc.patterns["drop_channels"] == "main force only"
    assert "velocity_m_s" in loc.findings[0] and "in compression" in loc.findings[0]


def test_pattern_one_leg_and_condition_dependence():
    def inj(test, channel, damper, t):
        if channel in ("stroke_m", "main_force_N") and damper == 3 and test.startswith("drop"):
            c = int(test[-1])
            return NOISE[channel] * 3.0 * c * np.sin(2 * np.pi * 4.0 * t) * (t > DROPS[c]["td"])
        return 0.0

    res, phases = make_residuals(np.random.default_rng(13), inject=inj)
    loc = L.locate(res, phases)
    assert loc.patterns["drop_channels"] == "stroke and force together"
    assert loc.patterns["legs"] == "one leg only (damper 3)"
    assert loc.patterns["conditions"] == "condition 2 worse than condition 1"
    assert loc.patterns["scope"] == "drops only"
    assert {c.damper for c in loc.significant} == {3}


# --------------------------------------------------------------------------
# outputs
# --------------------------------------------------------------------------


def _check_plain(v):
    if isinstance(v, dict):
        for k, x in v.items():
            assert isinstance(k, str)
            _check_plain(x)
    elif isinstance(v, list):
        for x in v:
            _check_plain(x)
    else:
        assert v is not None
        assert type(v) in (bool, int, float, str), type(v)


def test_to_dict_is_toml_serialisable_and_figures_written(injected, null, tmp_path):
    res, _, loc = injected
    d = loc.to_dict()
    _check_plain(d)
    try:
        import tomli_w
    except ImportError:  # pragma: no cover
        tomli_w = None
    if tomli_w is not None:
        back = tomllib.loads(tomli_w.dumps(d))
        assert back["findings"] == loc.findings
        assert len(back["channels"]) == len(loc.channels)
        assert back["channels"][0]["channel"] == "accel_m_s2"
    table = loc.summary_table()
    assert table.count("\n") == len(loc.channels) + 2 and table.startswith("| test |")
    p1 = L.mismatch_map_figure(loc, tmp_path / "map.png")
    p2 = L.spectra_figure(null[0], res, tmp_path / "spectra.png", labels=("null", "injected"))
    for p in (p1, p2):
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_refined_scan_finds_a_narrow_valley_in_a_rugged_landscape():
    """The start scan of one-parameter candidates (lsdjax.diagnose._select.refine_scan) on a
    landscape shaped like the measured aux-joint gap's chi-square/N: 111 near neutral, a broad
    basin (25 at 1.5 mm), a valley 10 % wide down to 1.8 at 2.1 mm, and ripples every 0.03 mm
    (local minima where a local optimiser stops).  An isolated valley with no basin around it
    would be missed: the first level's points are a factor 2.9 apart."""
    from lsdjax.diagnose._select import refine_scan

    def cost(x):
        r = np.log(x / 2.1e-3)
        return 111.0 - 86.0 * np.exp(-(r / 1.0) ** 2) - 23.0 * np.exp(-(r / 0.1) ** 2) + 1.0 * np.sin(2 * np.pi * x / 3e-5)

    calls = []

    def evaluate(trials):
        calls.append(len(trials))
        return [cost(x) if name == "gap" else (x - 3.0) ** 2 for name, x in trials]

    found = refine_scan({"gap": (2e-5, 4e-3), "other": (0.5, 10.0)}, evaluate)
    gap, c, c0 = found["gap"]
    assert abs(gap / 2.1e-3 - 1) < 0.05 and c < c0
    assert abs(found["other"][0] / 3.0 - 1) < 0.05
    assert sum(calls) == 2 * 18 and len(calls) == 4  # all names batched a level at a time
    assert refine_scan({"flat": (1.0, 2.0)}, lambda t: [5.0] * len(t)) == {}  # nothing beats the start


def test_tilt_start_from_touchdown_times():
    """asymmetric_landing's start: legs dropped from h + dh_k touch down dh_k / v_td later; the tilt
    follows from the legs' stroke onsets (lsdjax.diagnose._run.tilt_start)."""
    from types import SimpleNamespace

    from lsdjax.diagnose._run import tilt_start

    g, h, tx, ty = 9.81, 0.04, -2.5e-3, 8.0e-3
    t = np.arange(0.0, 0.3, 2e-4)
    drops = []
    for h_c in (0.04, 0.10):
        strokes = {}
        for k in (1, 2, 3, 4):
            psi = (k - 1) * np.pi / 2
            t_td = np.sqrt(2 * (h_c + tx * np.cos(psi) + ty * np.sin(psi)) / g)
            strokes[k] = np.where(t > t_td, 0.5 * (t - t_td), 0.0)  # a stroke rising at 0.5 m/s from touchdown
        drops.append(SimpleNamespace(stroke_m=strokes, time_s=t, drop_height_m=h_c))
    ds = SimpleNamespace(drops=lambda: drops)
    got = tilt_start(ds, [1, 2, 3, 4], g)
    assert got["asymmetric_landing.tilt_x_m"] == pytest.approx(tx, abs=3e-4)
    assert got["asymmetric_landing.tilt_y_m"] == pytest.approx(ty, abs=3e-4)
    level = [SimpleNamespace(stroke_m={k: np.where(t > 0.09, 0.5 * (t - 0.09), 0.0) for k in (1, 2, 3, 4)}, time_s=t, drop_height_m=h)]
    assert tilt_start(SimpleNamespace(drops=lambda: level), [1, 2, 3, 4], g) is None  # level: nothing to start from


#: The modules of the locate step, lowest first: each imports only from those before it.
LAYERS = ("_noise", "_phases", "_spectra", "_statistics", "_prose", "_figures", "_locate")


def test_locate_modules_import_one_way_and_reexport():
    """No piece imports a later one (nor _locate) at run time, and every name the package, the
    benchmarks and the tests use as ``_locate.<name>`` is still there."""
    import ast
    from pathlib import Path

    import lsdjax.diagnose as D

    root = Path(D.__file__).parent
    for k, name in enumerate(LAYERS):
        tree = ast.parse((root / f"{name}.py").read_text())
        for node in tree.body:  # top level only: an ``if TYPE_CHECKING:`` block is not run
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                assert node.module in LAYERS[:k], f"{name} imports .{node.module}"
    used = ["ChannelResidual", "PHASE_NAMES", "detect_phases", "detect_quasi_static_phases", "locate",
            "mismatch_map_figure", "noise_rms", "spectra_figure", "BAND_FACTOR"]
    for n in used + list(L.__all__):
        assert hasattr(L, n), n
