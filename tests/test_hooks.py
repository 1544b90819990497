"""The candidates' start hooks and the one drop path (fast: nothing is compiled or integrated).

The hooks (:meth:`lsdjax.catalogue.Candidate.hint`) give the diagnosis loop each candidate's
start from what is located: a body mode's spectral peak in its band, a tilt from the legs'
touchdown times (checked on small synthetic inputs with known answers).  The drop path: :meth:`Simulation.drop`, the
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


BOUND_X = CATALOGUE["asymmetric_landing"].bounds("tilt_x_m")


def _evidence(drops, located="nothing"):
    legs = sorted({k for t in DATASETS[drops] for k in t.stroke_m})
    return Evidence(DATASETS[drops], legs, G, lambda: accel_peaks(LOCATED[located]))


def test_tilt_hint_recovers_the_tilt_the_touchdowns_imply():
    """A leg dropped from h + dh touches down dh / v_td later: the hook reads the tilt back from the times."""
    hint = CATALOGUE["asymmetric_landing"].hint(_evidence("tilted"))
    assert hint.values["tilt_x_m"] == pytest.approx(-2.5e-3, abs=3e-4)
    assert hint.values["tilt_y_m"] == pytest.approx(8.0e-3, abs=3e-4)
    assert "tilt_y_m 8.0" in hint.note and "mm" in hint.note
    clipped = CATALOGUE["asymmetric_landing"].hint(_evidence("clipped")).values
    assert clipped["tilt_x_m"] == pytest.approx(0.95 * BOUND_X[1])  # beyond the bound: 95 % of it
    assert CATALOGUE["asymmetric_landing"].hint(_evidence("level")) is None  # nothing to start from
    assert CATALOGUE["asymmetric_landing"].hint(_evidence("three_legs")) is None  # the tilt needs all four legs


@pytest.mark.parametrize("located, want_hz", [("in_band", 27.46), ("second_only", 57.25), ("nothing", None)])
def test_body_mode_hint_is_the_first_located_peak_in_its_band(located, want_hz):
    """The first significant acceleration peak between twice the mode's lowest frequency and its highest."""
    hint = CATALOGUE["body_flexibility"].hint(_evidence("level", located))
    if want_hz is None:
        assert hint is None
    else:
        assert hint.values == {"frequency_hz": want_hz} and f"{want_hz:.1f} Hz" in hint.note


@pytest.mark.parametrize("effects", [
    ["body_flexibility", "asymmetric_landing", "strut_compliance"],
    ["asymmetric_landing", "compliant_ground", "body_flexibility"],
])
def test_hints_apply_in_catalogue_order_whatever_the_order_of_effects(effects):
    notes = []
    got = apply_hints([c for c in CATALOGUE if c in effects], _evidence("tilted", "in_band"), notes)  # as the loop calls it
    assert got["body_flexibility"] == {"body_flexibility.frequency_hz": 27.46}
    assert set(got["asymmetric_landing"]) == {"asymmetric_landing.tilt_x_m", "asymmetric_landing.tilt_y_m"}
    assert got.get("strut_compliance", {}) == {} and got.get("compliant_ground", {}) == {}  # no hook: the catalogue's start
    assert [n.split(" ")[0] for n in notes] == ["body_flexibility", "asymmetric_landing"]


@pytest.mark.parametrize("located, want_hz", [("in_band", 61.7), ("second_only", 57.25), ("nothing", None)])
def test_the_extensions_hint_reads_the_winners_residual_in_its_own_range(located, want_hz):
    """second_body_mode's start: the first located peak in its own range (40-200 Hz), located once, then kept."""
    notes, calls = [], []
    ev = Evidence([], [1, 2, 3, 4], G, lambda: calls.append(1) or accel_peaks(LOCATED[located]))
    got = apply_hints(["second_body_mode"], ev, notes)
    assert got == {"second_body_mode": {} if want_hz is None else {"second_body_mode.frequency_hz": want_hz}}
    assert len(notes) == (0 if want_hz is None else 1)
    assert ev.accel_peaks_hz == tuple(accel_peaks(LOCATED[located])) and len(calls) == 1


def test_second_mode_hint_reads_its_own_band():
    """57.25 Hz is in the second mode's range (40-200 Hz) and the first mode's band (10-150 Hz); 3 Hz in neither."""
    ev = Evidence([], [1], G, lambda: [3.0, 57.25])
    assert CATALOGUE["second_body_mode"].hint(ev).values == {"frequency_hz": 57.25}
    assert CATALOGUE["body_flexibility"].hint(Evidence([], [1], G, lambda: [3.0, 8.0])) is None
    assert CATALOGUE["strut_compliance"].hint(ev) is None  # no hook: the catalogue's start


def test_tilt_start_is_the_hook_applied():
    ds = SimpleNamespace(drops=lambda: DATASETS["tilted"])
    hint = CATALOGUE["asymmetric_landing"].hint(_evidence("tilted"))
    assert tilt_start(ds, [1, 2, 3, 4], G) == {f"asymmetric_landing.{k}": v for k, v in hint.values.items()}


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
    # traced once for the program cache's export and, that failing, once more by plain jit: the same path both times
    assert spy and all(call == ("Landing", {"from_release": True, "config": Simulation(mean_params).solver}) for call in spy)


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
