"""Landing-side candidate effects: exact neutrality, the documented direction, the series-compliance algebra,
and their concealment in synthetic campaigns."""

import numpy as np
import pytest

from lsdjax.catalogue import CATALOGUE, build_variant
from lsdjax.physics import smooth
from lsdjax.physics.transducer import TransducerDynamics
from lsdjax.simulation import simulate_drops
from lsdjax.synth import parse_conceal

TS = np.linspace(0.0, 0.4, 2001)
LANDING_SIDE = ("body_flexibility", "second_body_mode", "strut_compliance", "main_joint_freeplay", "aux_joint_freeplay", "compliant_ground",
                "transducer_dynamics", "transducer_resonance", "asymmetric_landing")


@pytest.fixture(scope="module")
def base(mean_params):
    return simulate_drops(build_variant({}), {1: mean_params, 3: mean_params}, 0.10, TS)


def test_all_landing_side_candidates_at_neutral_are_the_paper_model(mean_params, base):
    neutral = {n: {p: CATALOGUE[n].neutral(p) for p in CATALOGUE[n].fit} for n in LANDING_SIDE}
    out = simulate_drops(build_variant(neutral), {1: mean_params, 3: mean_params}, 0.10, TS)
    for leg in (1, 3):
        for ch, ref in base[leg].items():
            scale = np.max(np.abs(ref))
            # the added states change the solver's step sequence only: agreement at the tolerance level
            assert np.max(np.abs(out[leg][ch] - ref)) < 2e-4 * scale, ch


def test_smooth_clip_is_exactly_zero_for_zero_gap():
    x = np.linspace(-1e-2, 1e-2, 101)
    assert np.all(np.asarray(smooth.clip_symmetric(x, 0.0, 1e-5)) == 0.0)
    # within w/2 at the corners (x = +-a), within w^2 / (4 |x -+ a|) away from them
    err = np.abs(np.asarray(smooth.clip_symmetric(x, 1e-3, 1e-7)) - np.clip(x, -1e-3, 1e-3))
    assert np.max(err) <= 0.5e-7 * (1 + 1e-9)
    far = np.minimum(np.abs(x - 1e-3), np.abs(x + 1e-3)) > 1e-4
    assert np.max(err[far]) <= 1e-14 / (4 * 1e-4) * (1 + 1e-6)


def test_transducer_at_zero_is_the_identity_and_lags_otherwise():
    import jax.numpy as jnp

    t = jnp.linspace(0, 0.1, 501)
    x = jnp.sin(2 * jnp.pi * 40 * t)
    same = TransducerDynamics().observe(t, {"main_force_N": x})["main_force_N"]
    assert np.allclose(np.asarray(same), np.asarray(x), rtol=0, atol=1e-15)
    lagged = np.asarray(TransducerDynamics(force_lag_s=2e-3).observe(t, {"main_force_N": x})["main_force_N"])
    # first-order low-pass at 40 Hz: amplitude 1/sqrt(1+(w tau)^2)
    w = 2 * np.pi * 40 * 2e-3
    assert np.max(np.abs(lagged[250:])) == pytest.approx(1 / np.sqrt(1 + w * w), rel=0.02)


@pytest.mark.parametrize("name, values, check", [
    ("strut_compliance", {"compliance_m_N": 1e-6}, "cushioned"),
    ("main_joint_freeplay", {"gap_m": 1.5e-3}, "cushioned"),
    ("compliant_ground", {"stiffness_factor": 0.02}, "later_onset"),
    ("aux_joint_freeplay", {"gap_m": 2e-3}, "main_spike"),
    ("body_flexibility", {"mass_fraction": 0.3, "frequency_hz": 30.0, "damping_ratio": 0.05}, "accel_oscillates"),
    ("asymmetric_landing", {"tilt_x_m": 0.01}, "legs_differ"),
])
def test_documented_direction(mean_params, base, name, values, check):
    out = simulate_drops(build_variant({name: values}), {1: mean_params, 3: mean_params}, 0.10, TS)
    if check == "cushioned":  # the documented signature: touchdown acceleration spike halved, peak force later
        assert np.max(out[1]["accel_m_s2"]) < 0.6 * np.max(base[1]["accel_m_s2"])
        assert TS[np.argmin(out[1]["main_force_N"])] > TS[np.argmin(base[1]["main_force_N"])] + 2e-3
    elif check == "main_spike":  # the main strut takes the touchdown load alone until the aux dead band closes
        early = TS < 0.16
        assert np.min(out[1]["main_force_N"][early]) < 1.3 * np.min(base[1]["main_force_N"])
    elif check == "later_onset":
        onset = lambda f: TS[np.argmax(np.abs(f) > 200.0)]
        assert onset(out[1]["main_force_N"]) > onset(base[1]["main_force_N"]) + 0.8e-3
        assert np.max(out[1]["accel_m_s2"]) < 0.4 * np.max(base[1]["accel_m_s2"])
    elif check == "accel_oscillates":
        d = out[1]["accel_m_s2"] - base[1]["accel_m_s2"]
        spec = np.abs(np.fft.rfft(d * np.hanning(len(d))))
        f = np.fft.rfftfreq(len(d), TS[1] - TS[0])
        assert 15.0 < f[np.argmax(spec)] < 45.0 and np.std(d) > 1.0
    else:  # leg 1 at +x is 10 mm higher, leg 3 at -x 10 mm lower: touchdown later / earlier
        onset = lambda s: TS[np.argmax(s > 1e-4)]
        assert onset(out[1]["stroke_m"]) > onset(base[1]["stroke_m"]) > onset(out[3]["stroke_m"])


def test_series_compliance_stroke_rate_is_consistent(mean_params):
    """The damper's stroke under a series compliance (index-reduced algebra) integrates its velocity."""
    from lsdjax.simulation import Simulation

    v = build_variant({"strut_compliance": {"compliance_m_N": 1e-6}})
    out = Simulation(mean_params, landing=v.landing).drop(0.10, t_end_s=0.3, sample_rate_hz=20000.0)
    t, s, v = out["time_s"], out["stroke_m"], out["velocity_m_s"]
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    assert np.max(np.abs(s - s[0] - integral)) < 1e-5 * np.max(s)  # measured 1.9e-7 m of 20 mm
    # the strut shortens by the damper stroke plus c F_p
    assert np.allclose(out["main_shortening_m"] - out["stroke_m"], 1e-6 * out["pressure_force_N"], atol=1e-7)


def test_conceal_draws_within_range_and_is_seeded():
    a, b = parse_conceal("body_flexibility,compliant_ground", 3), parse_conceal("body_flexibility,compliant_ground", 3)
    assert a == b and parse_conceal("body_flexibility", 4) != a
    for name, vals in a.items():
        for p, (lo, hi) in CATALOGUE[name].conceal.items():
            assert lo <= vals[p] <= hi
    given = parse_conceal("aux_joint_freeplay:gap_m=0.002", 1)
    assert given == {"aux_joint_freeplay": {"gap_m": 0.002}}
    from lsdjax import LsdjaxError

    with pytest.raises(LsdjaxError, match="gap_m"):
        parse_conceal("aux_joint_freeplay:gap_m=1.0", 1)
    with pytest.raises(LsdjaxError, match="warp"):
        parse_conceal("warp", 1)


def test_a_second_body_mode_adds_its_own_oscillation(mean_params):
    """Two modes (the catalogue's body_flexibility + second_body_mode): against the first mode alone,
    the acceleration gains an oscillation near the second mode's frequency; the momentum stays the
    rigid model's (the two modal masses come out of the rigid part, so the free-fall phase is unchanged)."""
    one = {"body_flexibility": {"mass_fraction": 0.3, "frequency_hz": 30.0, "damping_ratio": 0.05}}
    two = {**one, "second_body_mode": {"mass_fraction": 0.12, "frequency_hz": 62.0, "damping_ratio": 0.03}}
    legs = {1: mean_params, 3: mean_params}  # the legs of the other tests: the one-mode program is theirs
    a = simulate_drops(build_variant(one), legs, 0.10, TS)[1]
    b = simulate_drops(build_variant(two), legs, 0.10, TS)[1]
    d = b["accel_m_s2"] - a["accel_m_s2"]
    spec = np.abs(np.fft.rfft(d * np.hanning(len(d))))
    f = np.fft.rfftfreq(len(d), TS[1] - TS[0])
    assert 50.0 < f[np.argmax(spec)] < 70.0 and np.std(d) > 1.0
    free = TS < 0.1  # before touchdown (0.143 s from 0.10 m): the body falls at -g with or without the modes
    assert np.allclose(b["accel_m_s2"][free], a["accel_m_s2"][free], atol=1e-9)


def test_an_extension_is_tried_only_with_what_it_extends():
    from types import SimpleNamespace

    from lsdjax.errors import ParameterError
    from lsdjax.catalogue import parse_effects
    from lsdjax.diagnose._run import pair_partners

    assert CATALOGUE["second_body_mode"].extends == "body_flexibility"
    assert "extends body_flexibility" in CATALOGUE["second_body_mode"].describe()
    with pytest.raises(ParameterError, match="second_body_mode extends body_flexibility"):
        parse_effects("strut_compliance,second_body_mode")
    assert parse_effects("body_flexibility,second_body_mode") == ["body_flexibility", "second_body_mode"]
    ranking = [SimpleNamespace(names=n, failed=f) for n, f in
               [((), False), (("body_flexibility",), False), (("strut_compliance",), True), (("compliant_ground",), False)]]
    effects = ["body_flexibility", "second_body_mode", "strut_compliance", "compliant_ground"]
    assert pair_partners(("body_flexibility",), ranking, effects) == (["second_body_mode"], ["compliant_ground"])
    assert pair_partners(("compliant_ground",), ranking, effects) == ([], ["body_flexibility"])
    # a candidate the located evidence started is re-examined with the winner, even below the best partners
    assert pair_partners(("compliant_ground",), ranking, effects, ["strut_compliance"]) == ([], ["body_flexibility", "strut_compliance"])
    assert pair_partners(("compliant_ground",), ranking, effects, ["compliant_ground", "second_body_mode"]) == ([], ["body_flexibility"])


@pytest.mark.parametrize("phi, f0, zeta", [(0.3, 40.0, 0.02), (0.1, 60.0, 0.03)])
def test_a_body_mode_rings_at_its_coupled_frequency(mean_params, base, phi, f0, zeta):
    """The acceleration residual of a body mode peaks near f / sqrt(1 - phi) (the rigid part moves nearly
    freely at tens of Hz), the relation the diagnosis's body-mode starts invert
    (lsdjax.physics.body_flexibility.uncoupled_frequency_hz), not at the mode's own f."""
    from lsdjax.physics.body_flexibility import uncoupled_frequency_hz

    a = simulate_drops(build_variant({"body_flexibility": {"mass_fraction": phi, "frequency_hz": f0, "damping_ratio": zeta}}),
                       {1: mean_params, 3: mean_params}, 0.10, TS)[1]
    d = (a["accel_m_s2"] - base[1]["accel_m_s2"])[TS > 0.15]  # after touchdown (0.143 s from 0.10 m)
    n = 16 * len(d)  # zero-padded: a bin of 0.16 Hz
    spec = np.abs(np.fft.rfft(d * np.hanning(len(d)), n))
    peak = np.fft.rfftfreq(n, TS[1] - TS[0])[np.argmax(spec)]
    coupled = f0 / np.sqrt(1.0 - phi)
    assert abs(peak - coupled) < 0.03 * coupled < abs(peak - f0)
    assert abs(uncoupled_frequency_hz(peak, phi) - f0) < 0.03 * f0


def test_the_ground_family_has_its_own_damping_and_exponent(mean_params):
    """compliant_ground's damping and exponent act apart from its stiffness: on a soft pad (kappa 0.02) a
    ten times more damped ground loads the strut earlier (the damping force rises with the footpad's
    speed from first contact) and with a higher touchdown spike, and a larger exponent (r 1.4: stiffer
    beyond the 1 mm reference depth, where a soft pad's 20-30 mm penetration lies) raises the spike;
    the derivatives with respect to all three are finite and nonzero at neutral."""
    import jax
    import jax.numpy as jnp

    from lsdjax.simulation import drop_channels
    from lsdjax.solver import adjoint

    legs = {1: mean_params, 3: mean_params}
    soft = {"stiffness_factor": 0.02}
    runs = {k: simulate_drops(build_variant({"compliant_ground": {**soft, **v}}), legs, 0.10, TS)[1]
            for k, v in {"soft": {}, "damped": {"damping_factor": 10.0}, "exponent": {"exponent_ratio": 1.4}}.items()}
    onset = lambda f: TS[np.argmax(np.abs(f) > 200.0)]  # noqa: E731
    assert onset(runs["damped"]["main_force_N"]) < onset(runs["soft"]["main_force_N"]) - 2e-4
    spike = {k: np.max(r["accel_m_s2"][TS < 0.16]) for k, r in runs.items()}
    assert spike["damped"] > 1.5 * spike["soft"] and spike["exponent"] > 1.2 * spike["soft"]
    ts = jnp.asarray(TS[::4])

    def force(x):
        v = build_variant({"compliant_ground": {"stiffness_factor": x[0], "damping_factor": x[1], "exponent_ratio": x[2]}})
        out, _ = drop_channels(v, mean_params, 0.10, 1.0, ts, adjoint=adjoint("forward"), from_release=True)
        return jnp.sum(out["main_force_N"] ** 2) * 1e-8

    g = np.asarray(jax.jacfwd(force)(jnp.ones(3)))
    assert np.all(np.isfinite(g)) and np.all(np.abs(g) > 0)


def test_second_order_transducer_is_the_identity_at_zero_and_rings_otherwise():
    """transducer_resonance's filter: the identity at tau = 0; an underdamped one overshoots a step by
    exp(-pi zeta / sqrt(1 - zeta^2)) and rings at its natural frequency; a chain applies both sensor models."""
    import jax.numpy as jnp

    from lsdjax.physics.transducer import SensorChain, TransducerResonance, second_order_low_pass

    t = jnp.linspace(0, 0.2, 1001)  # 5 kHz, the campaigns' rate
    x = jnp.sin(2 * jnp.pi * 40 * t) + (t > 0.05)
    same = TransducerResonance().observe(t, {"main_force_N": x, "stroke_m": x})
    assert np.array_equal(np.asarray(same["main_force_N"]), np.asarray(x))
    assert np.array_equal(np.asarray(same["stroke_m"]), np.asarray(x))  # the kinematics are never filtered
    zeta, f_n = 0.2, 400.0
    step = np.asarray(second_order_low_pass(jnp.asarray((np.arange(1001) >= 10) * 1.0), 2e-4, 1 / (2 * np.pi * f_n), zeta))
    assert np.max(step) - 1.0 == pytest.approx(np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)), rel=0.05)
    ring = step[10:] - 1.0
    crossings = np.flatnonzero(np.diff(np.sign(ring[:100])) != 0)
    period = 2 * np.mean(np.diff(crossings)) * 2e-4
    assert 1 / period == pytest.approx(f_n * np.sqrt(1 - zeta**2), rel=0.05)
    chain = SensorChain((TransducerDynamics(force_lag_s=1e-3), TransducerResonance(force_period_s=4e-4, force_damping_ratio=zeta)))
    both = np.asarray(chain.observe(t, {"main_force_N": x})["main_force_N"])
    lag_only = np.asarray(TransducerDynamics(force_lag_s=1e-3).observe(t, {"main_force_N": x})["main_force_N"])
    res_of_lag = np.asarray(TransducerResonance(force_period_s=4e-4, force_damping_ratio=zeta).observe(t, {"main_force_N": jnp.asarray(lag_only)})["main_force_N"])
    assert np.allclose(both, res_of_lag, atol=1e-12) and not np.allclose(both, lag_only, atol=1e-3)


def test_a_body_mode_seen_at_the_accelerometer_changes_the_acceleration_only(mean_params, base):
    """accel_participation: with the accelerometer on a resonant bracket (phi = 0, s = 0.5) the strut forces
    and strokes are the paper's model's exactly and the acceleration rings; with a body mode (phi 0.2)
    a participation of 0.5 raises the acceleration's ringing against s = 0."""
    legs = {1: mean_params, 3: mean_params}
    mode = {"mass_fraction": 0.2, "frequency_hz": 40.0, "damping_ratio": 0.03}
    bracket = simulate_drops(build_variant({"body_flexibility": {**mode, "mass_fraction": 0.0, "accel_participation": 0.5}}),
                             legs, 0.10, TS)[1]
    # against the same states without participation (the modal states alone change the solver's steps)
    still = simulate_drops(build_variant({"body_flexibility": {**mode, "mass_fraction": 0.0}}), legs, 0.10, TS)[1]
    for ch in ("stroke_m", "main_force_N", "aux_force_N"):
        assert np.array_equal(bracket[ch], still[ch])
    assert np.std(bracket["accel_m_s2"] - still["accel_m_s2"]) > 1.0
    rigid_seat = simulate_drops(build_variant({"body_flexibility": mode}), legs, 0.10, TS)[1]
    on_mode = simulate_drops(build_variant({"body_flexibility": {**mode, "accel_participation": 0.5}}), legs, 0.10, TS)[1]
    after = TS > 0.15
    ring = lambda r: np.std((r["accel_m_s2"] - base[1]["accel_m_s2"])[after])  # noqa: E731
    assert ring(on_mode) > 1.5 * ring(rigid_seat)
    assert np.allclose(on_mode["main_force_N"], rigid_seat["main_force_N"], rtol=0, atol=1e-6 * np.max(np.abs(base[1]["main_force_N"])))
