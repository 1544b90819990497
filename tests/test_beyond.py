"""Beyond the catalogue: the discovered-term effect (lsdjax.physics.discovered_term), its place in the model and in
params.toml (lsdjax.catalogue), and the stage's linear forms (lsdjax.diagnose._beyond)."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lsdjax.catalogue import build_variant, discovered_of
from lsdjax.errors import ParameterError
from lsdjax.params import load_parameter_set, save_parameter_set
from lsdjax.physics.discovered_term import PLACES, DiscoveredSensorTerm, DiscoveredTerm, discovered_effect
from lsdjax.diagnose import _beyond as B

CONFIG = os.path.join(os.path.dirname(__file__), "..", "configs", "paper.toml")


@pytest.fixture(scope="module")
def params():
    return load_parameter_set(CONFIG).parameters(1)


def test_every_place_and_term_is_readable():
    for place in PLACES.values():
        assert place.terms and place.where in ("damper", "landing", "sensors")
        names = [t.name for t in place.terms]
        assert len(set(names)) == len(names)
        for t in place.terms:
            assert t.reading(1.0) != t.reading(-1.0)  # each sign names its own mechanism
            assert B.coefficient_unit(place.name, t.name)
    assert B.coefficient_unit("damper_force", "v*|v|") == "N s^2/m^2"
    assert B.coefficient_unit("body_balance", "vc") == "N s/m"
    assert B.coefficient_unit("orifice_law", "Q*|Q|") == "Pa s^2/m^6"
    assert B.coefficient_unit("transducers", "F") == "m/N"


def test_zero_coefficients_change_nothing(params):
    from lsdjax.simulation import drop_channels

    ts = jnp.linspace(0.0, 0.3, 601)
    terms = [discovered_effect(p, [t.name for t in PLACES[p].terms]) for p in PLACES]
    run = jax.jit(lambda v: drop_channels(v, params, 0.04, 1, ts)[0])
    a, b = run(build_variant({})), run(build_variant({}, discovered=terms))
    from lsdjax.synth import DEFAULT_NOISE

    noise = {"stroke_m": DEFAULT_NOISE["stroke_m"], "main_force_N": DEFAULT_NOISE["force_N"], "aux_force_N": DEFAULT_NOISE["force_N"],
             "accel_m_s2": DEFAULT_NOISE["accel_m_s2"]}
    for k, sigma in noise.items():  # the same model: only the compiled program differs (its rounding, through the adaptive steps)
        x, y = np.asarray(a[k]), np.asarray(b[k])
        # a hundredth of a recording's noise: the rounding differences, grown by the adaptive steps, not the model
        assert np.sqrt(np.mean((x - y) ** 2)) < 1e-2 * sigma, k


def test_force_places_add_their_sum(params):
    ctx = {"stroke_m": jnp.asarray(0.02), "velocity_m_s": jnp.asarray(-0.5), "p1_Pa": jnp.asarray(4e6), "p2_Pa": jnp.asarray(2e6),
           "body_v_m_s": jnp.asarray(-1.2), "main_shortening_m": jnp.asarray(0.02), "penetration_m": jnp.asarray(1e-3),
           "penetration_rate_m_s": jnp.asarray(0.3)}
    t = DiscoveredTerm("damper_force", ["v*|v|", "s*v"], [100.0, 2000.0])
    out, _ = t(ctx, jnp.zeros(0), params)
    np.testing.assert_allclose(float(out["damper_force_N"]), 100.0 * -0.5 * 0.5 + 2000.0 * 0.02 * -0.5)
    out, _ = DiscoveredTerm("body_balance", ["vc*|vc|"], [-6.0])(ctx, jnp.zeros(0), params)
    np.testing.assert_allclose(float(out["body_force_N"]), 6.0 * 1.44)  # drag: upward on a falling body
    out, _ = DiscoveredTerm("seal_friction", ["sign(v)"], [50.0])(ctx, jnp.zeros(0), params)
    assert out["damper_force_N"] == out["friction_force_N"] and float(out["damper_force_N"]) == pytest.approx(-50.0)
    out, _ = DiscoveredTerm("seal_friction", ["p1*sign(v)"], [1e-5])(ctx, jnp.zeros(0), params)
    patm = float(params.constants.atmospheric_pressure_Pa)
    assert float(out["damper_force_N"]) == pytest.approx(-1e-5 * (4e6 - patm))  # on chamber 1's gauge pressure
    out, _ = DiscoveredTerm("ground_contact", ["d+*dd"], [1e6])(ctx, jnp.zeros(0), params)
    assert float(out["ground_normal_N"]) == pytest.approx(1e6 * 1e-3 * 0.3, rel=1e-3)
    away = dict(ctx, penetration_m=jnp.asarray(-0.01))
    assert float(DiscoveredTerm("ground_contact", ["d+"], [1e9])(away, jnp.zeros(0), params)[0]["ground_normal_N"]) == 0.0


def test_input_places_change_the_orifice_and_the_chambers(params):
    q, s = 2.0e-4, 0.03
    ctx = {"flow_m3_s": jnp.asarray(q), "stroke_m": jnp.asarray(s), "p1_Pa": jnp.asarray(1e6), "p2_Pa": jnp.asarray(4e6),
           "v1_m3": jnp.asarray(1e-4), "v2_m3": jnp.asarray(2e-5)}
    mod = DiscoveredTerm("orifice_law", ["Q", "Q*|Q|", "s*Q"], [1e8, 1e12, 1e9]).modify(ctx, jnp.zeros(0), params)
    dp = float(mod["orifice_linear_resistance_Pa_s_m3"]) * q  # the loss the orifice port adds
    assert dp == pytest.approx(1e8 * q + 1e12 * q * abs(q) + 1e9 * s * q)
    mod = DiscoveredTerm("chamber_law", ["1", "p0/p"], [0.1, 0.5]).modify(ctx, jnp.zeros(0), params)
    b = float(params.damper.liquid_bulk_modulus_Pa)
    assert float(mod["chamber_compliance1_m3_Pa"]) == pytest.approx((0.1 + 0.5 * 1e5 / 1e6) * 1e-4 / b)
    assert float(mod["chamber_compliance2_m3_Pa"]) == pytest.approx((0.1 + 0.5 * 1e5 / 4e6) * 2e-5 / b)


def test_sensor_term_and_its_errors():
    out = {"main_force_N": jnp.asarray([1000.0, 2000.0]), "accel_m_s2": jnp.asarray([10.0, -5.0]), "stroke_m": jnp.asarray([0.0, 0.01])}
    seen = DiscoveredSensorTerm(["a", "F"], [12.0, 1e-8]).observe(None, out)
    np.testing.assert_allclose(np.asarray(seen["main_force_N"]), [1120.0, 1940.0])
    np.testing.assert_allclose(np.asarray(seen["stroke_m"]), [1e-5, 0.01 + 2e-5])
    with pytest.raises(KeyError, match="accel_m_s2"):
        DiscoveredSensorTerm(["a"]).observe(None, {"main_force_N": jnp.zeros(2)})
    with pytest.raises(KeyError, match="no term"):
        DiscoveredTerm("damper_force", ["v^7"])
    with pytest.raises(ValueError, match="coefficients"):
        DiscoveredTerm("damper_force", ["v"], [1.0, 2.0])
    with pytest.raises(ValueError, match="observation model"):
        DiscoveredTerm("transducers", ["a"])
    v = build_variant({}, discovered=[DiscoveredSensorTerm(["a"], [1.0]), DiscoveredTerm("ground_contact", ["d+"], [1.0])])
    assert isinstance(v.sensors, DiscoveredSensorTerm)
    names = [e.name for e in v.landing.effects]
    assert names.index("discovered_ground_contact") == names.index("ground_contact") + 1 < names.index("ground_friction")


def test_params_toml_carries_a_discovered_term(tmp_path):
    pset = load_parameter_set(CONFIG)
    table = {"body_balance": {"terms": ["vc*|vc|"], "coefficients": [-5.5], "units": ["N s^2/m^2"], "reading": "drag"}}
    path = tmp_path / "p.toml"
    save_parameter_set(pset.replace(extra={"lsdjax": {"discovered": table}}), path)
    found = discovered_of(load_parameter_set(path))
    assert len(found) == 1 and found[0].place == "body_balance" and float(found[0].coefficients[0]) == -5.5
    for bad, match in ((({"nowhere": {"terms": ["v"], "coefficients": [1.0]}}), "unknown place"),
                       ({"damper_force": {"terms": ["v^9"], "coefficients": [1.0]}}, "unknown term"),
                       ({"damper_force": {"terms": ["v"], "coefficients": [1.0, 2.0]}}, "coefficient"),
                       ({"damper_force": {"terms": ["v"], "coefficients": [float("nan")]}}, "finite"),
                       ({"damper_force": {"terms": ["v"]}}, "expected terms")):
        with pytest.raises(ParameterError, match=match):
            discovered_of(pset.replace(extra={"lsdjax": {"discovered": bad}}))


def _columns():
    from lsdjax.diagnose import _problem as P

    return B.columns_of(P.Layout.of([]), [], places=("damper_force",))[0]


def test_choose_finds_the_right_terms_and_merges_aliases():
    cols = _columns()  # cd_scale then damper_force's 8 terms
    rng = np.random.default_rng(0)
    n = 4000
    j = rng.normal(size=(n, cols.size))
    j[:, cols.of_place("damper_force")[5]] = 2.0 * j[:, cols.of_place("damper_force")[4]]  # s^2 indistinguishable from s
    x = np.zeros(cols.size)
    x[0], x[cols.of_place("damper_force")[1]], x[cols.of_place("damper_force")[6]] = 0.3, 0.2, -0.15
    r = -(j @ x) + rng.normal(size=n)
    ch = B.choose(r, j, cols, "damper_force", n)
    names = [cols.terms[c - 1][1] for c in ch.sub]
    assert names == ["v*|v|", "s^3"]
    np.testing.assert_allclose(ch.step[1:], [0.2, -0.15], atol=0.05)
    assert ch.aliases == {cols.of_place("damper_force")[4]: ["s^2"]}
    # no structure: nothing is chosen
    assert B.choose(rng.normal(size=n), j, cols, "damper_force", n).sub == ()
    labels = np.repeat(np.arange(20), n // 20)
    conf = B._confidence(r, j, cols, "damper_force", n, labels, np.random.default_rng(1), ch.sub)
    assert min(conf.values()) > 0.9


def test_normal_equations_match_least_squares():
    rng = np.random.default_rng(3)
    a, r = rng.normal(size=(300, 4)) * [1.0, 1e3, 1e-3, 5.0], rng.normal(size=300)
    nm = B._Normal(r, a, np.repeat(np.arange(6), 50))
    c2, x = nm.solve([0, 2, 3])
    ref = B._lstsq(a[:, [0, 2, 3]], r)
    np.testing.assert_allclose(x, ref, rtol=1e-8)
    assert c2 == pytest.approx(float(np.sum((r + a[:, [0, 2, 3]] @ ref) ** 2)))
    w = np.array([2.0, 0.0, 1.0, 1.0, 0.0, 2.0])
    rows = np.concatenate([np.tile(np.arange(b * 50, b * 50 + 50), int(k)) for b, k in enumerate(w)])
    c2w, xw = nm.solve([1, 3], w)
    np.testing.assert_allclose(xw, B._lstsq(a[rows][:, [1, 3]], r[rows]), rtol=1e-8)


@pytest.mark.slow
def test_release_sensitivity_of_a_body_force_matches_finite_differences(params):
    """From the release, a constant force on the body: the forward pass's tangent against a central difference."""
    from lsdjax.solver import adjoint
    from lsdjax.simulation import drop_channels

    ts = jnp.linspace(0.0, 0.4, 2001)

    def main_force(c):
        v = build_variant({}, discovered=[DiscoveredTerm("body_balance", ["1"], jnp.stack([c]))])
        return drop_channels(v, params, 0.04, 1, ts, adjoint=adjoint("forward"), keys=("main_force_N",), from_release=True,
                             config=B.RELEASE_CONFIG)[0]["main_force_N"]

    _, tangent = jax.jit(lambda c: jax.jvp(main_force, (c,), (1.0,)))(0.0)
    f = jax.jit(main_force)
    fd = (np.asarray(f(0.5)) - np.asarray(f(-0.5))) / 1.0
    assert np.max(np.abs(fd)) > 10.0  # a 1 N push on the body shifts the touchdown: tens of N at the front per N
    rms = lambda x: float(np.sqrt(np.mean(x * x)))  # noqa: E731
    # the step held under the footpad mode's limit in the free fall: without it the tangent grew to 1e8 N per N
    assert rms(np.asarray(tangent) - fd) < 0.1 * rms(fd)


@pytest.fixture(scope="module")
def drag_campaigns(tmp_path_factory):
    """A campaign with a drag on the body (a test effect outside the catalogue) and its null twin (same seed)."""
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    from beyond_catalogue import RigDrag
    from lsdjax.synth import make_campaign

    root = tmp_path_factory.mktemp("beyond")
    return {"drag": make_campaign(root / "drag", seed=5, landing_effects=(RigDrag(2.0),)), "null": make_campaign(root / "null", seed=5)}


def _discover_leg1(path, places=tuple(PLACES)):
    from lsdjax.data import load_dataset
    from lsdjax.diagnose import _problem as P
    from lsdjax.diagnose._select import MemberFit

    pset = load_parameter_set(CONFIG)
    rec = P.drop_records(load_dataset(path), [1])  # one leg: the stage's passes a quarter of a campaign's
    layout = P.Layout.of([])
    fit = MemberFit.paper(layout)
    return B.discover(layout, fit, rec, {1: pset.parameters(1)}, places=places)


@pytest.mark.slow
def test_a_concealed_body_drag_is_found_at_its_place_with_its_form(drag_campaigns):
    d = _discover_leg1(drag_campaigns["drag"])
    assert d.significant and d.place == "body_balance" and d.places[0].place == "body_balance"
    assert d.terms == ["vc*|vc|"]
    assert abs(d.coefficients[0] + 2.0) < max(3 * d.std_errors[0], 0.1)  # the drag of 2 kg/m, recovered
    assert "aerodynamic or rig drag" in d.text and "N s^2/m^2" in d.text
    assert d.chi2_after < d.chi2_before and all(g > 0.01 for g in d.heldout.values())
    assert d.params_table()["body_balance"]["terms"] == ["vc*|vc|"]


@pytest.mark.slow
def test_a_pressure_energised_seal_is_found_at_the_seal(tmp_path):
    """A seal whose friction grows with chamber 1's pressure, its switch five times wider than the library's: the
    Gauss-Newton refit through the model has to converge for the seal's place to beat the orifice's linear losses."""
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    from beyond_catalogue import PressureSeal
    from lsdjax.synth import make_campaign

    # the places that compete for it (the others take a second pass from the release, or are far behind)
    d = _discover_leg1(make_campaign(tmp_path / "seal", seed=7, damper_effects=(PressureSeal(6.0e-6),)),
                       places=("damper_force", "orifice_law", "seal_friction"))
    assert d.significant and d.place == "seal_friction"
    k = d.terms.index("p1*sign(v)")
    assert abs(d.coefficients[k] - 6.0e-6) < 0.15 * 6.0e-6  # mu A_s recovered within 15 %
    assert "pressure-energised piston seal" in d.text and d.chi2_after < 0.2 * d.chi2_before


@pytest.mark.slow
def test_no_structure_is_found_in_its_null_twin(drag_campaigns):
    d = _discover_leg1(drag_campaigns["null"])
    assert not d.significant and d.params_table() == {}
    assert not any(f.significant for f in d.places)


def test_sweep_and_simulate_take_the_discovered_term(tmp_path):
    from lsdjax.sweep import landing_of

    pset = load_parameter_set(CONFIG)
    table = {"body_balance": {"terms": ["vc*|vc|"], "coefficients": [-3.0]},
             "transducers": {"terms": ["a"], "coefficients": [10.0]}}
    carried = pset.replace(extra={"lsdjax": {"discovered": table}})
    landing, kept, left_out = landing_of(carried)
    assert [e.name for e in landing.effects][-1] == "discovered_body_balance"
    assert kept == {"discovered_body_balance": {"vc*|vc|": -3.0}} and left_out == ("discovered_transducers",)
    assert landing_of(pset) == (None, {}, ())


@pytest.mark.slow
def test_simulate_runs_the_improved_model_with_its_discovered_term():
    from lsdjax.simulate import build_campaign

    pset = load_parameter_set(CONFIG)
    carried = pset.replace(extra={"lsdjax": {"discovered": {"body_balance": {"terms": ["vc*|vc|"], "coefficients": [-5.0]}}}})
    _, plain, _, _ = build_campaign(pset, [1], [1], False)
    _, dragged, _, _ = build_campaign(carried, [1], [1], False)
    # the drag slows the fall: a later, softer touchdown
    assert np.max(np.abs(dragged[1]["main_force_N"])) < np.max(np.abs(plain[1]["main_force_N"]))
    def touchdown_s(run):  # when the stroke first passes 0.1 mm, interpolated between samples
        s, t = run["stroke_m"], run["time_s"]
        i = int(np.argmax(s > 1e-4))
        return float(t[i - 1] + (1e-4 - s[i - 1]) / (s[i] - s[i - 1]) * (t[i] - t[i - 1]))

    assert touchdown_s(dragged[1]) > touchdown_s(plain[1])


def test_a_catalogue_finding_the_term_explains_is_withdrawn():
    import math
    from types import SimpleNamespace as NS

    from lsdjax.diagnose._run import withdrawal

    n = 10_000
    with_term = NS(chi2_after=1000.0, terms=["vc*|vc|"], significant=True, place="body_balance")
    # the term alone does as well: the finding's parameter buys less than the threshold
    alone = NS(chi2_after=1010.0, terms=["vc*|vc|"], significant=True, place="body_balance")
    w = withdrawal("body_flexibility", 3, with_term, alone, n)
    assert w["finding"] == "body_flexibility" and w["place"] == "body_balance"
    assert math.isclose(w["delta_bic"], -10.0 + 3 * math.log(n))
    # the finding still lowers the criterion by more than 50 beside the term: it stays
    assert withdrawal("body_flexibility", 3, with_term, NS(**{**vars(alone), "chi2_after": 1300.0}), n) == {}
    # a term that is not significant on the paper's model alone withdraws nothing
    assert withdrawal("body_flexibility", 3, with_term, NS(**{**vars(alone), "significant": False}), n) == {}
    assert withdrawal("body_flexibility", 3, with_term, None, n) == {}
    # alone, the term recruits another library term to stand in for the finding: the named effect stays
    assert withdrawal("body_flexibility", 3, with_term, NS(**{**vars(alone), "terms": ["vc*|vc|", "vc"]}), n) == {}


def test_a_kept_finding_takes_the_values_refitted_with_the_term():
    from types import SimpleNamespace as NS

    from lsdjax.diagnose._run import joint_values

    values = {"cd_scale": 1.05, "viscous_seal_friction.viscous_coefficient_N_s_m": 503.0, "cd_factor_damper_3": 1.002}
    errors = {"cd_scale": 0.01, "viscous_seal_friction.viscous_coefficient_N_s_m": 26.0, "cd_factor_damper_3": 0.001}
    disc = NS(free_values={"cd_scale": 1.07, "viscous_seal_friction.viscous_coefficient_N_s_m": 599.5, "cd_factor.2": 1.0013},
              free_errors={"cd_scale": 0.02, "viscous_seal_friction.viscous_coefficient_N_s_m": 3.0, "cd_factor.2": 0.0005})
    v, e = joint_values(values, errors, disc, [1, 3, 4])  # the second leg is damper 3
    assert v == {"cd_scale": 1.07, "viscous_seal_friction.viscous_coefficient_N_s_m": 599.5, "cd_factor_damper_3": 1.0013}
    assert e["viscous_seal_friction.viscous_coefficient_N_s_m"] == 3.0 and e["cd_factor_damper_3"] == 0.0005
