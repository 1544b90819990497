"""lsdjax's smooth model against the sharp event-restart reference (``benchmarks/sharp_reference.py``).

The reference integrates the same equations with sharp switches (cavitation,
stick/slip, contact modes) in numpy/scipy (RK45, rtol 1e-8, terminal events and
restarts), as the paper did with ode45 + events.  Agreement is measured as
``RRMS = sqrt(sum (smooth - sharp)^2 / sum sharp^2)`` per channel.

Measured with the default model (end stops and ground clamp on the exact C1
``smooth.ramp``) and ``configs/paper.toml`` (mean damper).  "default" = the
Smoothing widths users get, lsdjax at its default SolverConfig (tsit5, rtol
1e-6, atol 1e-8); "w/10" = every switch width in ``p.smoothing`` divided by 10
(the two scales ``cavitation_volume_scale_m3`` and ``minimum_pressure_Pa``
kept), same solver; "w/100" = widths / 100 with the solver tightened to rtol
1e-9 / atol 1e-11 (at rtol 1e-6 the solver's own error, ~2e-5 to 1e-3, would
hide the last decade).

(a) drop from 0.04 m, 0-0.5 s at 5 kHz (2501 samples)::

    channel               default   w/10      w/100     limit (default)
    stroke_m              1.28e-4   2.14e-5   2.03e-6   4e-4
    main_force_N          1.10e-3   4.43e-4   6.67e-5   3.5e-3
    aux_force_N           9.23e-4   1.98e-4   2.89e-5   3e-3
    accel_m_s2            3.52e-3   1.68e-3   2.80e-4   1e-2
    ground_normal_N       1.27e-3   2.87e-4   4.42e-5   4e-3
    p1_Pa                 1.44e-4   2.03e-5   2.53e-6   4.5e-4
    p2_Pa                 1.50e-4   3.44e-5   6.19e-6   4.5e-4
    vapor2_m3             7.54e-2   6.41e-3   6.20e-4   0.2
    friction_force_N      1.17e-2   4.27e-3   5.35e-5   3.5e-2
    ground_tangential_N   1.22e-2   3.51e-3   1.95e-4   3.5e-2

  Chamber 1 never cavitates in either model (vapor1 = 0 exactly).  The 7.5 %
  on the chamber-2 vapour volume is the cavitation width: the smooth model holds
  the pressure ``w_P ln(V_v/eps_V)`` ~ 1.2 kPa below ``P_v``, where the
  air-liquid mixture is very compliant; it falls 12x per decade of width.  The
  ~1.2 % on the two friction forces sits at the stick->slip instants
  (0.21-0.24 s, 0.39-0.42 s), where the sharp force drops by ``K a_r s_r0`` ~ 65 N:
  in slip the smooth state creeps ``~ w_s ln(v t / w_s)`` past ``s_r0``, which
  moves the next switch by a fraction of a millisecond.  The smooth solver's own
  error at default widths is negligible (rtol 1e-9 changes none of the default
  column in the digits shown); the reference's (rtol 1e-8 vs 1e-10) is below 2e-7.

(b) quasi-static test, last cycle 380-760 s at 30 Hz (11401 samples)::

    channel            default    w/10      w/100     limit (default)
    damper_force_N     4.59e-5    3.55e-5   3.53e-5   1.5e-4
    friction_force_N   7.71e-4    5.96e-4   5.93e-4   2.5e-3
    p1_Pa              4.2e-15    (the same algebraic pressure; limit 1e-10)

  without the 3 samples at the machine reversals (380, 570, 760 s)::

    damper_force_N     2.93e-5    3.45e-6   3.96e-7
    friction_force_N   4.93e-4    5.79e-5   6.66e-6
    max |force diff|   1.01 N     0.12 N    0.014 N     (limit 3 N at default)

  At a reversal instant the sharp friction force jumps (slip level
  ``K (1 + a_r e^{-|v|/b}) s_r0`` -> break-away level ``K (1 + a_r) s_r0``,
  about 12 N, because the machine speed reverses instantly); the reference
  reports the value after the jump, the smooth model the one before it.  That
  residual does not depend on the widths, so the convergence check leaves these
  3 samples out.  Before the end stops moved to ``smooth.ramp`` this comparison
  showed +278 N within ~50 um of full extension (``gated_positive``'s dip of
  -0.28 w times the 1e8 N/m stop stiffness; default force RRMS 1.48e-3, drop
  main-force RRMS 3.1e-3); :func:`test_quasi_static_end_stop_artifact` guards it.

Thresholds are about 3x the measured values (room for platform and
library-version noise in adaptive step sequences, not for a change in physics).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lsdjax as L

# finite differences and sharp references through whole landings (minutes): CI runs them, the fast tier skips them
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]


def _load_reference():
    name = "lsdjax_bench_sharp_reference"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / "sharp_reference.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


S = _load_reference()

DROP_HEIGHT_M = 0.04
DROP_TS = np.linspace(0.0, 0.5, 2501)
QS_TS = np.linspace(380.0, 760.0, 11401)
QS_REVERSAL = np.isclose(np.mod(QS_TS + 1.0, 190.0), 1.0)  # 380, 570, 760 s

# channel: (measured RRMS at default widths, limit)
DROP_LIMITS = {
    "stroke_m": (1.28e-4, 4e-4),
    "main_force_N": (1.10e-3, 3.5e-3),
    "aux_force_N": (9.23e-4, 3e-3),
    "accel_m_s2": (3.52e-3, 1e-2),
    "ground_normal_N": (1.27e-3, 4e-3),
    "p1_Pa": (1.44e-4, 4.5e-4),
    "p2_Pa": (1.50e-4, 4.5e-4),
    "vapor2_m3": (7.54e-2, 0.2),
    "friction_force_N": (1.17e-2, 3.5e-2),
    "ground_tangential_N": (1.22e-2, 3.5e-2),
}
QS_LIMITS = {  # smooth output name, reference name, measured, limit
    "damper_force_N": ("force_N", 4.59e-5, 1.5e-4),
    "friction_force_N": ("friction_force_N", 7.71e-4, 2.5e-3),
    "p1_Pa": ("p1_Pa", 4.2e-15, 1e-10),
}
WIDTHS = ("cavitation_pressure_width_Pa", "friction_displacement_width_m", "friction_velocity_width_m_s", "flow_width_m3_s",
          "contact_width_m", "contact_force_width_N", "strut_width_m", "end_stop_width_m")


def reduced_widths(p, factor):
    """``p`` with every switch width of ``p.smoothing`` divided by ``factor``."""
    w = p.smoothing
    kw = {f: getattr(w, f) for f in ("cavitation_volume_scale_m3", "minimum_pressure_Pa")}
    return p.replace(smoothing=L.Smoothing(**{f: getattr(w, f) / factor for f in WIDTHS}, **kw))


def _np_outputs(sol):
    return {k: np.asarray(v) for k, v in sol.outputs.items() if k != "state"}


@pytest.fixture(scope="module")
def params():
    return L.load_parameter_set(ROOT / "configs" / "paper.toml").parameters("mean")


@pytest.fixture(scope="module")
def drop_run():
    system = L.Landing()
    ts = jnp.asarray(DROP_TS)
    return jax.jit(lambda p, h: L.solve(system, p, system.initial_state(p, h), 0.0, 0.5, ts))


@pytest.fixture(scope="module")
def drop_run_tight():
    """The same drop at rtol 1e-9 / atol 1e-11, for the narrowest widths."""
    system = L.Landing()
    ts = jnp.asarray(DROP_TS)
    cfg = L.SolverConfig(rtol=1e-9, atol=1e-11, max_steps=100_000)
    return jax.jit(lambda p, h: L.solve(system, p, system.initial_state(p, h), 0.0, 0.5, ts, cfg))


@pytest.fixture(scope="module")
def qs_run():
    system = L.QuasiStatic()
    ts = jnp.asarray(QS_TS)
    cfg = L.SolverConfig(dt0=1e-3, max_steps=100_000)
    return jax.jit(lambda p: L.solve(system, p, system.initial_state(p), 0.0, 760.0, ts, cfg, jump_ts=system.jump_times()))


@pytest.fixture(scope="module")
def sharp_drop(params):
    return S.drop_sharp(params, DROP_HEIGHT_M, DROP_TS, rtol=1e-8)


@pytest.fixture(scope="module")
def smooth_drops(drop_run, drop_run_tight, params):
    out = {fac: _np_outputs(L.check(drop_run(reduced_widths(params, fac) if fac != 1 else params, DROP_HEIGHT_M), f"drop, widths/{fac}"))
           for fac in (1, 10)}
    out[100] = _np_outputs(L.check(drop_run_tight(reduced_widths(params, 100), DROP_HEIGHT_M), "drop, widths/100, rtol 1e-9"))
    return out


@pytest.fixture(scope="module")
def sharp_qs(params):
    return S.quasi_static_sharp(params, QS_TS)


@pytest.fixture(scope="module")
def smooth_qs(qs_run, params):
    return {fac: _np_outputs(L.check(qs_run(reduced_widths(params, fac) if fac != 1 else params), f"quasi-static, widths/{fac}"))
            for fac in (1, 10)}


# ----------------------------------------------------------------------------- (a) drop


def test_sharp_reference_event_sequence(sharp_drop):
    """The reference really switches: touchdown, chamber-2 cavitation and collapse, seal and ground stick-slip."""
    n = sharp_drop["event_counts"]
    assert n.get("touch") == 1 and n.get("cavitate2") == 1 and n.get("collapse2") == 1
    assert n.get("seal_slip", 0) >= 2 and n.get("seal_stick", 0) >= 2 and n.get("ground_slip", 0) >= 2
    assert "cavitate1" not in n and "lift" not in n
    t_cav = [t for t, labels, _, _ in sharp_drop["event_log"] if "cavitate2" in labels or "collapse2" in labels]
    assert 0.0903 < t_cav[0] < t_cav[1] < 0.095  # touchdown at sqrt(2h/g) = 90.3 ms


@pytest.mark.parametrize("channel", list(DROP_LIMITS))
def test_drop_rrms_default_widths(channel, smooth_drops, sharp_drop):
    measured, limit = DROP_LIMITS[channel]
    err = S.rrms(smooth_drops[1][channel], sharp_drop[channel])
    assert err < limit, f"{channel}: RRMS {err:.3e} (measured {measured:.2e} when written), limit {limit:.1e}"


def test_drop_chamber1_never_cavitates(smooth_drops, sharp_drop):
    assert np.max(np.abs(sharp_drop["vapor1_m3"])) == 0.0
    assert np.max(np.abs(smooth_drops[1]["vapor1_m3"])) < 1e-12


def test_drop_cavitation_window_matches(smooth_drops, sharp_drop):
    """The smooth vapour volume exceeds 1 mm^3 only inside the sharp model's cavitation interval (+- 1 sample)."""
    t_on, t_off = [t for t, labels, _, _ in sharp_drop["event_log"] if "cavitate2" in labels or "collapse2" in labels]
    t = DROP_TS[smooth_drops[1]["vapor2_m3"] > 1e-9]
    assert t.size > 0 and t[0] >= t_on - 2e-4 and t[-1] <= t_off + 2e-4


def test_drop_disagreement_shrinks_with_widths(smooth_drops, sharp_drop):
    """The smooth model tends to the sharp one as the widths shrink.

    Widths / 10 (default solver): every channel's RRMS falls 2.1x (accel) to 12x
    (vapour), required >= 1.5x.  Widths / 100 (rtol 1e-9): 12.6x (accel) to 220x
    (seal friction) below the default-width RRMS, required >= 6x.
    """
    for channel in DROP_LIMITS:
        e1 = S.rrms(smooth_drops[1][channel], sharp_drop[channel])
        e10 = S.rrms(smooth_drops[10][channel], sharp_drop[channel])
        e100 = S.rrms(smooth_drops[100][channel], sharp_drop[channel])
        assert e10 < e1 / 1.5, f"{channel}: RRMS {e1:.2e} at default widths, {e10:.2e} at widths/10"
        assert e100 < e1 / 6.0, f"{channel}: RRMS {e1:.2e} at default widths, {e100:.2e} at widths/100"


# ----------------------------------------------------------------------------- (b) quasi-static


@pytest.mark.parametrize("channel", list(QS_LIMITS))
def test_quasi_static_rrms_default_widths(channel, smooth_qs, sharp_qs):
    ref_name, measured, limit = QS_LIMITS[channel]
    np.testing.assert_allclose(smooth_qs[1]["stroke_m"], sharp_qs["stroke_m"], rtol=0, atol=1e-12)  # same machine motion
    err = S.rrms(smooth_qs[1][channel], sharp_qs[ref_name])
    assert err < limit, f"{channel}: RRMS {err:.3e} (measured {measured:.2e} when written), limit {limit:.1e}"


def test_quasi_static_force_converges_with_widths(smooth_qs, sharp_qs):
    """Widths / 10: force RRMS 2.9e-5 -> 3.5e-6, friction 4.9e-4 -> 5.8e-5 (8.5x each; reversal instants excluded), required 5x."""
    keep = ~QS_REVERSAL
    assert keep.sum() == QS_TS.size - 3
    for name, ref in (("damper_force_N", "force_N"), ("friction_force_N", "friction_force_N")):
        e1 = S.rrms(smooth_qs[1][name][keep], sharp_qs[ref][keep])
        e10 = S.rrms(smooth_qs[10][name][keep], sharp_qs[ref][keep])
        assert e10 < 0.2 * e1, f"{name}: RRMS {e1:.2e} at default widths, {e10:.2e} at widths/10"
    # on all samples the residual is the width-independent reversal jump (see the module docstring)


def test_quasi_static_end_stop_artifact(smooth_qs, sharp_qs):
    """Regression for the end-stop artifact this comparison found (+278 N near full extension, fixed with smooth.ramp).

    Pointwise, away from the reversal instants, the default-width force is within 1.01 N of the sharp one (limit 3 N).
    """
    keep = ~QS_REVERSAL
    diff = np.abs(smooth_qs[1]["damper_force_N"] - sharp_qs["force_N"])[keep]
    assert diff.max() < 3.0, f"max |smooth - sharp| = {diff.max():.1f} N at stroke {sharp_qs['stroke_m'][keep][np.argmax(diff)] * 1e6:.1f} um"
