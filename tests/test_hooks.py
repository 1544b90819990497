"""The candidates' start hooks and the one drop path (fast: nothing is compiled or integrated).

The hooks (:meth:`lsdjax.catalogue.Candidate.hint`) must give the diagnosis loop exactly the
starts and notes its candidate-specific code gave before they existed; the reference functions
below are that code, kept here as the oracle.  The drop path: :meth:`Simulation.drop`, the
catalogue's variants, the campaign wrapper and the sweep's landing program all reach
:func:`lsdjax.simulation.drop_solution`, the one landing integration.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from lsdjax import catalogue
from lsdjax.catalogue import CATALOGUE, Evidence, build_variant
from lsdjax.diagnose._run import accel_peaks, apply_hints, tilt_start

G = 9.81


# ----------------------------------------------------------------------------- the old code (the oracle)
def _old_screen_starts(located0, effects, dataset, legs, g):
    """diagnose_loop's body_flexibility and asymmetric_landing starts before the hooks (from git history)."""
    starts, notes = {e: {} for e in effects}, []
    lo_f, hi_f = CATALOGUE["body_flexibility"].bounds("frequency_hz")
    acc = [c for c in located0.channels if c.channel == "accel_m_s2" and c.significant and c.spectrum.significant
           and 2 * lo_f <= c.spectrum.peak_hz <= hi_f]
    if "body_flexibility" in effects and acc:
        f = float(acc[0].spectrum.peak_hz)
        starts["body_flexibility"]["body_flexibility.frequency_hz"] = f
        notes.append(f"body_flexibility fitted from the acceleration residual's spectral peak, {f:.1f} Hz.")
    tilt = _old_tilt_start(dataset, legs, g) if "asymmetric_landing" in effects else None
    if tilt:
        starts["asymmetric_landing"].update(tilt)
        notes.append("asymmetric_landing fitted from the tilt the legs' touchdown times imply: "
                     + ", ".join(f"{k.split('.')[1]} {1e3 * v:.2f} mm" for k, v in tilt.items()) + ".")
    return starts, notes


def _old_tilt_start(dataset, legs, gravity_m_s2, threshold_m=2.0e-4):
    if sorted(legs) != [1, 2, 3, 4]:
        return None
    tx, ty = [], []
    for t in dataset.drops():
        if not all(k in t.stroke_m for k in legs):
            return None
        v_td = float(np.sqrt(2.0 * gravity_m_s2 * t.drop_height_m))
        times = {}
        for k in legs:
            above = np.flatnonzero(np.asarray(t.stroke_m[k]) > threshold_m)
            if not len(above):
                return None
            times[k] = float(t.time_s[above[0]])
        dh = {k: v_td * (times[k] - np.mean(list(times.values()))) for k in legs}
        tx.append(0.5 * (dh[1] - dh[3]))
        ty.append(0.5 * (dh[2] - dh[4]))
    if not tx:
        return None
    x, y = float(np.mean(tx)), float(np.mean(ty))
    if max(abs(x), abs(y)) < 2.0e-4:
        return None
    lo, hi = CATALOGUE["asymmetric_landing"].bounds("tilt_x_m")
    clip = lambda v: float(np.clip(v, 0.95 * lo, 0.95 * hi))
    return {"asymmetric_landing.tilt_x_m": clip(x), "asymmetric_landing.tilt_y_m": clip(y)}


def _old_extension_start(name, located, notes):
    """extension_start before the hooks, given the winner's located residuals."""
    cand = CATALOGUE[name]
    if "frequency_hz" not in cand.fit:
        return {}
    lo_f, hi_f = cand.bounds("frequency_hz")
    acc = [c for c in located.channels if c.channel == "accel_m_s2" and c.significant and c.spectrum.significant
           and lo_f <= c.spectrum.peak_hz <= hi_f]
    if not acc:
        return {}
    f = float(acc[0].spectrum.peak_hz)
    notes.append(f"{name} fitted from the spectral peak of the winner's acceleration residual, {f:.1f} Hz.")
    return {f"{name}.frequency_hz": f}


# ----------------------------------------------------------------------------- small synthetic inputs
def _channel(channel, peak_hz, significant=True, spectrum_significant=True):
    return SimpleNamespace(channel=channel, significant=significant,
                           spectrum=SimpleNamespace(peak_hz=peak_hz, significant=spectrum_significant))


LOCATED = {
    # out of the first mode's band (below 2 x 5 Hz), not significant, a force channel, then the peak, then another
    "in_band": SimpleNamespace(channels=[_channel("accel_m_s2", 8.0), _channel("accel_m_s2", 27.31, significant=False),
                                         _channel("main_force_N", 30.0), _channel("accel_m_s2", 31.0, spectrum_significant=False),
                                         _channel("accel_m_s2", 27.46), _channel("accel_m_s2", 61.7)]),
    "second_only": SimpleNamespace(channels=[_channel("accel_m_s2", 3.0), _channel("accel_m_s2", 57.25)]),
    "nothing": SimpleNamespace(channels=[_channel("stroke_m", 25.0), _channel("accel_m_s2", 25.0, significant=False)]),
}


def _drops(tx, ty, legs=(1, 2, 3, 4), heights=(0.04, 0.10)):
    """Drops whose legs touch down as a vehicle tilted by ``(tx, ty)`` would (a stroke rising at 0.5 m/s)."""
    t = np.arange(0.0, 0.3, 2e-4)
    out = []
    for h in heights:
        strokes = {}
        for k in legs:
            psi = (k - 1) * np.pi / 2
            t_td = np.sqrt(2 * (h + tx * np.cos(psi) + ty * np.sin(psi)) / G)
            strokes[k] = np.where(t > t_td, 0.5 * (t - t_td), 0.0)
        out.append(SimpleNamespace(stroke_m=strokes, time_s=t, drop_height_m=h))
    return out


DATASETS = {
    "tilted": _drops(-2.5e-3, 8.0e-3),
    "clipped": _drops(0.03, -0.001),  # beyond the tilt's bound: clipped to 95 % of it
    "level": _drops(0.0, 0.0),
    "three_legs": _drops(-2.5e-3, 8.0e-3, legs=(1, 2, 3)),
}


@pytest.mark.parametrize("located", sorted(LOCATED))
@pytest.mark.parametrize("drops", sorted(DATASETS))
@pytest.mark.parametrize("effects", [
    ["body_flexibility", "asymmetric_landing", "strut_compliance"],
    ["asymmetric_landing", "compliant_ground", "body_flexibility"],  # another order: the notes keep the old order
    ["strut_compliance"],
])
def test_screen_hints_give_the_old_starts_and_notes(located, drops, effects):
    ds = SimpleNamespace(drops=lambda: DATASETS[drops])
    legs = sorted({k for t in DATASETS[drops] for k in t.stroke_m})
    want_starts, want_notes = _old_screen_starts(LOCATED[located], effects, ds, legs, G)
    notes = []
    ev = Evidence(ds.drops(), legs, G, lambda: accel_peaks(LOCATED[located]))
    got = apply_hints([c for c in CATALOGUE if c in effects], ev, notes)  # as diagnose_loop calls it
    assert {e: got.get(e, {}) for e in effects} == want_starts
    assert notes == want_notes


def test_the_synthetic_cases_exercise_every_branch():
    """The oracle's answers differ between the cases, so the comparison above tests something."""
    ds = lambda k: SimpleNamespace(drops=lambda: DATASETS[k])
    assert _old_tilt_start(ds("tilted"), [1, 2, 3, 4], G)["asymmetric_landing.tilt_y_m"] == pytest.approx(8.0e-3, abs=3e-4)
    assert _old_tilt_start(ds("clipped"), [1, 2, 3, 4], G)["asymmetric_landing.tilt_x_m"] == pytest.approx(0.95 * 0.02)
    assert _old_tilt_start(ds("level"), [1, 2, 3, 4], G) is None
    assert _old_tilt_start(ds("three_legs"), [1, 2, 3], G) is None
    starts, notes = _old_screen_starts(LOCATED["in_band"], ["body_flexibility"], ds("level"), [1, 2, 3, 4], G)
    assert starts["body_flexibility"] == {"body_flexibility.frequency_hz": 27.46} and len(notes) == 1
    assert _old_screen_starts(LOCATED["nothing"], ["body_flexibility"], ds("level"), [1, 2, 3, 4], G) == ({"body_flexibility": {}}, [])


@pytest.mark.parametrize("located", sorted(LOCATED))
def test_the_extensions_hint_gives_the_old_pair_start(located):
    want_notes, notes = [], []
    want = {e: _old_extension_start(e, LOCATED[located], want_notes) for e in ["second_body_mode"]}
    calls = []
    ev = Evidence([], [1, 2, 3, 4], G, lambda: calls.append(1) or accel_peaks(LOCATED[located]))
    assert apply_hints(["second_body_mode"], ev, notes) == want and notes == want_notes
    assert ev.accel_peaks_hz == tuple(accel_peaks(LOCATED[located])) and len(calls) == 1  # located once, then kept


def test_second_mode_hint_reads_its_own_band():
    """57.25 Hz is in the second mode's range (40-200 Hz) and the first mode's band (10-150 Hz); 3 Hz in neither."""
    ev = Evidence([], [1], G, lambda: [3.0, 57.25])
    assert CATALOGUE["second_body_mode"].hint(ev).values == {"frequency_hz": 57.25}
    assert CATALOGUE["body_flexibility"].hint(Evidence([], [1], G, lambda: [3.0, 8.0])) is None
    assert CATALOGUE["strut_compliance"].hint(ev) is None  # no hook: the catalogue's start


def test_tilt_start_is_the_hook_applied():
    ds = SimpleNamespace(drops=lambda: DATASETS["tilted"])
    assert tilt_start(ds, [1, 2, 3, 4], G) == _old_tilt_start(ds, [1, 2, 3, 4], G)


def test_the_loop_names_no_candidate():
    """diagnose_loop reaches the candidates' special knowledge through their hooks only."""
    import inspect

    from lsdjax.diagnose import _run

    src = inspect.getsource(_run.diagnose_loop)
    for name in CATALOGUE:
        assert f'"{name}"' not in src and f"'{name}'" not in src, name


# ----------------------------------------------------------------------------- the one drop path
class _Reached(Exception):
    pass


@pytest.fixture
def spy(monkeypatch):
    """Replace :func:`lsdjax.simulation.drop_solution` by a function that records its model and stops."""
    import lsdjax.simulation as S

    seen = []

    def fake(model, params, drop_height_m, leg, ts, **kw):
        seen.append((type(model).__name__, kw))
        raise _Reached

    monkeypatch.setattr(S, "drop_solution", fake)
    return seen


def test_simulation_drop_uses_the_one_drop_path(spy, mean_params):
    from lsdjax import Simulation

    with pytest.raises(_Reached):  # a save grid of its own, so the call is traced (not a cached program)
        Simulation(mean_params).drop(0.04, t_end_s=0.0123, sample_rate_hz=1000.0)
    assert spy == [("Landing", {"from_release": True, "config": Simulation(mean_params).solver})]


def test_the_catalogue_has_no_simulator_and_its_variants_take_the_drop_path(spy, mean_params):
    from lsdjax.simulation import ModelVariant, simulate_drops

    for gone in ("drop_channels", "simulate_drops", "_campaign_drops", "DROP_CONFIG", "free_fall_start"):
        assert not hasattr(catalogue, gone), gone
    v = build_variant({"body_flexibility": {"mass_fraction": 0.2}, "wall_compliance": {"wall_compliance_per_Pa": 5e-10},
                       "transducer_dynamics": {"delay_s": 1e-4}, "asymmetric_landing": {"tilt_x_m": 1e-3}})
    assert isinstance(v, ModelVariant)
    assert type(v.landing.effects[-1]).__name__ == "BodyMode" and type(v.landing.damper.effects[-1]).__name__ == "WallCompliance"
    assert type(v.sensors).__name__ == "TransducerDynamics" and float(v.asymmetry.tilt_x_m) == 1e-3
    with pytest.raises(_Reached):
        simulate_drops(v, {1: mean_params, 3: mean_params}, 0.04, np.linspace(0.0, 0.0137, 11))
    assert spy[-1][0] == "ModelVariant" and spy[-1][1]["from_release"] is False


def test_the_sweep_program_uses_the_one_drop_path(spy, mean_params):
    from lsdjax import Landing
    from lsdjax.sweep._program import _one_landing

    with pytest.raises(_Reached):
        _one_landing(Landing(), mean_params, {}, 1.2, 44.0)
    kind, kw = spy[0]
    assert kind == "Landing" and kw["from_release"] is True and kw["velocity_m_s"] == 1.2


def test_drop_solution_refuses_what_it_cannot_start(mean_params):
    import jax.numpy as jnp

    from lsdjax.simulation import drop_solution

    tilted = build_variant({"asymmetric_landing": {"tilt_x_m": 1e-3}})
    with pytest.raises(ValueError, match="leg"):
        drop_solution(tilted, mean_params, 0.04, None, jnp.linspace(0.0, 0.01, 3))
    with pytest.raises(ValueError, match="from_release"):
        drop_solution(tilted.landing, mean_params, 0.04, None, jnp.linspace(0.0, 0.01, 3), velocity_m_s=1.0)
