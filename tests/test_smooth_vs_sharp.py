"""lsdjax's smooth model against the sharp event-restart reference (``benchmarks/sharp_reference.py``).

The reference integrates the same equations with sharp switches (cavitation,
stick/slip, contact modes) in numpy/scipy (RK45, rtol 1e-8, terminal events and
restarts), as the paper did with ode45 + events.  Agreement is measured as
``RRMS = sqrt(sum (smooth - sharp)^2 / sum sharp^2)`` per channel.

Measured on this repository's default model and ``configs/paper.toml`` (mean
damper); lsdjax at its default SolverConfig (tsit5, rtol 1e-6, atol 1e-8).
"default" = the Smoothing widths users get; "w/10" = every switch width in
``p.smoothing`` divided by 10 (the two scales ``cavitation_volume_scale_m3`` and
``minimum_pressure_Pa`` kept).

(a) drop from 0.04 m, 0-0.5 s at 5 kHz (2501 samples)::

    channel               default    w/10      ratio   limit (default)
    stroke_m              2.79e-4    2.61e-5   10.7    1e-3
    main_force_N          3.09e-3    7.08e-4    4.4    1e-2
    aux_force_N           1.84e-3    2.27e-4    8.1    5e-3
    accel_m_s2            1.12e-2    2.73e-3    4.1    3e-2
    ground_normal_N       3.32e-3    3.64e-4    9.1    1e-2
    p1_Pa                 3.24e-4    2.41e-5   13.4    1e-3
    p2_Pa                 3.17e-4    3.63e-5    8.7    1e-3
    vapor2_m3             7.88e-2    6.58e-3   12.0    0.2
    friction_force_N      1.20e-2    4.27e-3    2.8    3e-2
    ground_tangential_N   1.55e-2    3.85e-3    4.0    4e-2

  Chamber 1 never cavitates in either model (vapor1 = 0 exactly).  The 7.9 %
  on the chamber-2 vapour volume is the cavitation width: the smooth model holds
  the pressure ``w_P ln(V_v/eps_V)`` ~ 1.2 kPa below ``P_v``, where the
  air-liquid mixture is very compliant; it falls 12x with the width.  About
  two thirds of the main-force/accel disagreement at default widths comes from
  the smooth end stops at touchdown (stroke < 50 um), which the sharp model omits:
  without ``EndStops`` the main force RRMS is 1.1e-3 and accel 3.5e-3.  The
  smooth solver's own error is negligible (rtol 1e-9 changes none of these in
  the 3 digits shown); the reference's (rtol 1e-8 vs 1e-10) is below 2e-7.

(b) quasi-static test, last cycle 380-760 s at 30 Hz (11401 samples)::

    channel            default    w/10      w/100     limit (default)
    damper_force_N     1.48e-3    3.66e-5   3.63e-5   4.5e-3
    friction_force_N   7.71e-4    5.96e-4   5.93e-4   2.5e-3
    p1_Pa              4.2e-15    (the same algebraic pressure; limit 1e-10)

  without the 3 samples at the machine reversals (380, 570, 760 s)::

    damper_force_N     1.48e-3    4.23e-6   3.96e-7
    friction_force_N   4.93e-4    5.79e-5   6.66e-6

  At a reversal instant the sharp friction force jumps (slip level
  ``K (1 + a_r e^{-|v|/b}) s_r0`` -> break-away level ``K (1 + a_r) s_r0``,
  about 12 N, because the machine speed reverses instantly); the reference
  reports the value after the jump, the smooth model the one before it.  That
  residual does not depend on the widths, so the convergence check leaves these
  3 samples out.  At default widths the force RRMS is dominated by the smooth
  end stops near full extension: ``EndStops`` adds up to +278 N (compression)
  within ~50 um of ``s = 0`` (``gated_positive``'s dip of -0.28 w times the
  1e8 N/m stop stiffness); without end stops the default-width RRMS is 4.6e-5.
  See :func:`test_quasi_static_end_stop_artifact`.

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
    "stroke_m": (2.79e-4, 1e-3),
    "main_force_N": (3.09e-3, 1e-2),
    "aux_force_N": (1.84e-3, 5e-3),
    "accel_m_s2": (1.12e-2, 3e-2),
    "ground_normal_N": (3.32e-3, 1e-2),
    "p1_Pa": (3.24e-4, 1e-3),
    "p2_Pa": (3.17e-4, 1e-3),
    "vapor2_m3": (7.88e-2, 0.2),
    "friction_force_N": (1.20e-2, 3e-2),
    "ground_tangential_N": (1.55e-2, 4e-2),
}
QS_LIMITS = {  # smooth output name, reference name, measured, limit
    "damper_force_N": ("force_N", 1.48e-3, 4.5e-3),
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
def qs_run():
    system = L.QuasiStatic()
    ts = jnp.asarray(QS_TS)
    cfg = L.SolverConfig(dt0=1e-3, max_steps=100_000)
    return jax.jit(lambda p: L.solve(system, p, system.initial_state(p), 0.0, 760.0, ts, cfg, jump_ts=system.jump_times()))


@pytest.fixture(scope="module")
def sharp_drop(params):
    return S.drop_sharp(params, DROP_HEIGHT_M, DROP_TS, rtol=1e-8)


@pytest.fixture(scope="module")
def smooth_drops(drop_run, params):
    return {fac: _np_outputs(L.check(drop_run(reduced_widths(params, fac) if fac != 1 else params, DROP_HEIGHT_M), f"drop, widths/{fac}"))
            for fac in (1, 10)}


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
    """Widths / 10 cut every channel's RRMS at least 2x (measured 2.8x to 13x): the smooth model tends to the sharp one."""
    for channel in DROP_LIMITS:
        e1 = S.rrms(smooth_drops[1][channel], sharp_drop[channel])
        e10 = S.rrms(smooth_drops[10][channel], sharp_drop[channel])
        assert e10 < 0.5 * e1, f"{channel}: RRMS {e1:.2e} at default widths, {e10:.2e} at widths/10"


# ----------------------------------------------------------------------------- (b) quasi-static


@pytest.mark.parametrize("channel", list(QS_LIMITS))
def test_quasi_static_rrms_default_widths(channel, smooth_qs, sharp_qs):
    ref_name, measured, limit = QS_LIMITS[channel]
    np.testing.assert_allclose(smooth_qs[1]["stroke_m"], sharp_qs["stroke_m"], rtol=0, atol=1e-12)  # same machine motion
    err = S.rrms(smooth_qs[1][channel], sharp_qs[ref_name])
    assert err < limit, f"{channel}: RRMS {err:.3e} (measured {measured:.2e} when written), limit {limit:.1e}"


def test_quasi_static_force_converges_with_widths(smooth_qs, sharp_qs):
    """Widths / 10: force RRMS 1.48e-3 -> 4.2e-6 and friction 4.9e-4 -> 5.8e-5 (reversal instants excluded)."""
    keep = ~QS_REVERSAL
    assert keep.sum() == QS_TS.size - 3
    for name, ref in (("damper_force_N", "force_N"), ("friction_force_N", "friction_force_N")):
        e1 = S.rrms(smooth_qs[1][name][keep], sharp_qs[ref][keep])
        e10 = S.rrms(smooth_qs[10][name][keep], sharp_qs[ref][keep])
        assert e10 < 0.2 * e1, f"{name}: RRMS {e1:.2e} at default widths, {e10:.2e} at widths/10"
    # on all samples the residual is the width-independent reversal jump (see the module docstring)


def test_quasi_static_end_stop_artifact(smooth_qs, sharp_qs):
    """Regression for the end-stop artifact this comparison found (fixed with smooth.ramp). Pointwise, away from the reversal instants, the default-width force should be within 5 N of the sharp one."""
    keep = ~QS_REVERSAL
    diff = np.abs(smooth_qs[1]["damper_force_N"] - sharp_qs["force_N"])[keep]
    assert diff.max() < 5.0, f"max |smooth - sharp| = {diff.max():.1f} N at stroke {sharp_qs['stroke_m'][keep][np.argmax(diff)] * 1e6:.1f} um"
