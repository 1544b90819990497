"""The catalogue search's pieces that need no campaign: the global stage's designs, the body mode's physical
starts, and the per-channel consistency of the ranking."""

import numpy as np
import pytest

from lsdjax.catalogue import CATALOGUE, Evidence, halton
from lsdjax.diagnose import _select as S


def _evidence(peaks):
    return Evidence([], [1], 9.81, lambda: peaks)


def test_halton_points_fill_the_cube_without_repeats():
    u = halton(64, 3)
    assert u.shape == (64, 3) and np.all((u > 0) & (u < 1))
    assert len({tuple(r) for r in np.round(u, 12)}) == 64
    for j in range(3):  # every eighth of each axis holds points
        assert len(set(np.floor(u[:, j] * 8).astype(int))) == 8


@pytest.mark.parametrize("name", [n for n, c in CATALOGUE.items() if len(c.fit) > 1])
def test_every_design_point_lies_inside_the_bounds(name):
    cand = CATALOGUE[name]
    points = cand.design(12, _evidence([55.0]))
    assert len(points) >= 12 and points == cand.design(12, _evidence([55.0]))  # deterministic
    for i, v in enumerate(points):  # the design sets every fitted parameter, a physical start those it knows
        assert set(v) == set(cand.fit) if i < 12 else set(v) <= set(cand.fit)
        for p, x in v.items():
            lo, hi = cand.bounds(p)
            assert lo <= x <= hi, (name, p, x)
    for p in cand.fit:  # the design spreads each parameter over most of its range
        xs = [v[p] for v in points[:12]]
        a, b = cand.design_range(p)
        assert max(xs) - min(xs) > 0.5 * abs(b - a) or max(xs) / min(xs) > 0.3 * max(a, b) / min(a, b)


def test_body_mode_physical_starts_invert_the_coupled_frequency():
    cand = CATALOGUE["body_flexibility"]
    extra = cand.design(12, _evidence([53.4]))[12:]
    assert len(extra) == 8
    for v in extra:
        assert v["frequency_hz"] == pytest.approx(53.4 * np.sqrt(1 - v["mass_fraction"]))
    assert {v["mass_fraction"] for v in extra} == {0.1, 0.2, 0.3, 0.4}
    assert cand.design(12, _evidence([]))[12:] == []  # no significant peak: no physical start
    assert cand.design(12, _evidence([3.0]))[12:] == []  # a peak outside the mode's band neither


def test_spoiled_channels_flags_a_channel_made_worse_beyond_noise_only():
    n = {"stroke_m": 20000, "main_force_N": 20000, "accel_m_s2": 5000}
    base = {"stroke_m": 44000.0, "main_force_N": 2.0e6, "accel_m_s2": 6000.0}
    # the forces fixed, the stroke 4x worse and the acceleration 30x worse: both flagged
    worse = {"stroke_m": 194000.0, "main_force_N": 3.0e4, "accel_m_s2": 1.85e5}
    assert S.spoiled_channels(worse, base, n) == ("stroke_m", "accel_m_s2")
    # a rise within five standard deviations (sqrt(2 N) = 200 for the stroke), or within a quarter of a badly fitted channel: not
    small = {"stroke_m": 44900.0, "main_force_N": 2.4e6, "accel_m_s2": 6100.0}
    assert S.spoiled_channels(small, base, n) == ()
    assert S.spoiled_channels(worse, base, {}) == ()  # no sample counts: nothing is checked


def test_a_candidate_that_spoils_a_channel_ranks_below_and_is_not_named():
    from lsdjax.diagnose import _problem as P

    layout = P.Layout.of(["compliant_ground", "transducer_dynamics"])

    def fit(names, chi2):
        theta = layout.neutral()
        if names == ("compliant_ground",):
            theta[layout.index("compliant_ground", "stiffness_factor")] = 0.05
        if names == ("transducer_dynamics",):
            theta[layout.index("transducer_dynamics", "force_lag_s")] = 1e-3
        return S.MemberFit("+".join(names) or "baseline", names, len(names) and len(CATALOGUE[names[0]].fit), np.zeros(1),
                           theta, chi2, True, False, 5, np.zeros(1))

    n_ch = {"stroke_m": 20000, "main_force_N": 20000, "accel_m_s2": 5000}
    base = {"stroke_m": 44000.0, "main_force_N": 2.0e6, "accel_m_s2": 6000.0}
    ground = {"stroke_m": 194000.0, "main_force_N": 3.0e4, "accel_m_s2": 1.85e5}  # the larger total gain
    sensor = {"stroke_m": 43900.0, "main_force_N": 6.0e5, "accel_m_s2": 5900.0}
    fits = [fit((), sum(base.values())), fit(("compliant_ground",), sum(ground.values())),
            fit(("transducer_dynamics",), sum(sensor.values()))]
    heldout = {"c1->c2": np.array([0.0, 0.5, 0.3]), "c2->c1": np.array([0.0, 0.5, 0.3])}
    ranked = S.score(fits, 45000, heldout, [base, ground, sensor], layout, n_ch)
    assert [s.label for s in ranked] == ["baseline", "transducer_dynamics", "compliant_ground"]
    assert ranked[2].spoils == ("stroke_m", "accel_m_s2") and not ranked[2].significant
    assert ranked[1].significant and ranked[1].spoils == ()
    # without sample counts the old order (by delta BIC alone) and both significant
    plain = S.score(fits, 45000, heldout, [base, ground, sensor], layout)
    assert [s.label for s in plain][1] == "compliant_ground" and plain[1].significant


def test_a_finding_that_leaves_chi2_far_above_the_noise_is_partial():
    """``explained``: the share of the baseline's excess over the noise a finding removes, and ``partial``
    when it leaves chi2/N above the threshold; the report's sentence says both numbers."""
    from lsdjax.diagnose import _report, _run

    n = 1000
    whole = _run.explained(50.0 * n, 1.02 * n, n)
    assert not whole["partial"] and abs(whole["explained_fraction"] - (50 - 1.02) / 49) < 1e-12
    part = _run.explained(6291.0 * n, 5462.0 * n, n)
    assert part["partial"] and abs(part["explained_fraction"] - 829 / 6290) < 1e-12
    line = _report.partial_line(part, "reynolds_discharge")
    assert "partial finding" in line and "5.46e+03" in line and "13 %" in line and "most of what is missing" in line
    mostly = _report.partial_line(_run.explained(202.0 * n, 8.87 * n, n), "compliant_ground")
    assert "96 %" in mostly and "most of what is missing" not in mostly and "the rest is something else" in mostly
    assert _run.explained(50.0 * n, None, n) == {}
    assert not _run.explained(3.0 * n, (_run.PARTIAL_IF_REDUCED_CHI2 - 1e-9) * n, n)["partial"]


_N = 1000  # residual samples of the constructed scores below


def _score(label, chi2, k, gains):
    """A constructed :class:`Score` of chi2/N ``chi2`` over ``_N`` samples, spread evenly over the four channels."""
    channels = ("stroke_m", "main_force_N", "aux_force_N", "accel_m_s2")
    return S.Score(label, tuple(label.split("+")), k, chi2 * _N, 0.0, 0.0, gains, True, False, True, {},
                   {c: chi2 * _N / 4 for c in channels})


def _ground_scores():
    """The paper's model and a ground-family finding of the Hunt-Crossley sand campaign's sizes (chi2/N 157 -> 7.17)."""
    return _score("baseline", 157.0, 0, {}), _score("compliant_ground", 7.17, 3, {"c1->c2": 0.93, "c2->c1": 0.927})


def test_a_pair_finding_reports_its_held_out_test_against_its_first_effect():
    """The report's finding section for a pair: the pair's held-out gains against its first effect alone,
    that effect's own against the paper's model, and the partial-finding sentence."""
    from types import SimpleNamespace

    from lsdjax.diagnose import _report, _run

    n = _N
    base, single = _ground_scores()
    pair = _score("compliant_ground+transducer_dynamics", 4.57, 7, {"c1->c2": 0.12, "c2->c1": 0.05})
    diag = SimpleNamespace(finding=pair.label, ranking=[base, single], combination=[single, pair], n_residuals=n,
                           heldout_by_channel={}, explained=_run.explained(base.chi2, pair.chi2, n), quasi_static_check={},
                           winner_values={}, winner_std_error={}, damper_sets={}, baseline_sets={})
    diag.partial = diag.explained["partial"]
    text = "\n".join(_report.finding_lines(diag))
    assert "compliant_ground+transducer_dynamics predicts c2 with 12.0 % less chi-square than compliant_ground alone" in text
    assert "compliant_ground+transducer_dynamics predicts c1 with 5.0 % less chi-square than compliant_ground alone" in text
    assert "compliant_ground predicts c2 with 93.0 % less chi-square than the paper's model" in text
    assert "A partial finding" in text and "not run for pairs" not in text


def test_baseline_errors_are_propagated_one_damper_parameter_at_a_time(monkeypatch):
    """``_baseline_columns``: one column per propagated baseline parameter, ``dr/db`` times its standard
    error by central differences; the discharge coefficient and a parameter known to worse than half its
    value are left out."""
    from types import SimpleNamespace

    from lsdjax.params import load_parameter_set, default_config_path

    base = load_parameter_set(default_config_path()).parameters("mean")
    legs = {1: base, 2: base.replace(air_content=2.0 * float(base.damper.air_content))}
    slope = {(1, "air_content"): 3.0, (2, "air_content"): -5.0, (1, "liquid_bulk_modulus_Pa"): 1e-9}

    def residual(p):  # a linear toy residual of two samples per leg in each leg's own parameters
        r = np.zeros(4)
        for (d, name), k in slope.items():
            v = float(getattr(p[d].damper, name))
            r[2 * (d - 1)] += k * v
            r[2 * (d - 1) + 1] += 0.5 * k * v
        return r

    monkeypatch.setattr(S, "_with_params", lambda data, records, p: p)
    monkeypatch.setattr(S, "evaluate", lambda layout, rows, data, width: ([data], [True]))
    monkeypatch.setattr(S, "_residual_np", lambda model, records: residual(model))
    fit = SimpleNamespace(names=("x",), u=np.zeros(1))
    errors = {1: {"air_content": 1e-6, "liquid_bulk_modulus_Pa": 1e6, "discharge_coefficient": 0.01},
              2: {"air_content": 2e-6, "stick_damping_N_s_m": 1e9}}
    cols, labels = S._baseline_columns(None, fit, None, SimpleNamespace(legs=[1, 2]), 1, legs, errors)
    assert len(cols) == 3  # Cd and the stick damping (error far beyond its value) left out
    assert labels == [(1, "air_content"), (1, "liquid_bulk_modulus_Pa"), (2, "air_content")]
    np.testing.assert_allclose(cols[0], [3e-6, 1.5e-6, 0, 0], rtol=1e-6)  # leg 1 air content
    np.testing.assert_allclose(cols[1], [1e-3, 5e-4, 0, 0], rtol=1e-6)  # leg 1 bulk modulus
    np.testing.assert_allclose(cols[2], [0, 0, -1e-5, -5e-6], rtol=1e-6)  # leg 2 air content


def test_a_pair_that_stays_partial_is_a_tentative_second_effect():
    """A second effect whose pair still leaves chi2/N above the partial limit is not named: the single
    effect is the finding, and the report, diagnosis.toml's reader (``Diagnosis.tentative``) and the
    note's sentence say which second effect was found and why it was not named."""
    from types import SimpleNamespace

    from lsdjax.diagnose import _report, _run

    n = _N
    base, single = _ground_scores()
    note = _run.Note("pairs", "pair_tentative", dict(reduced_chi2=7.17, single="compliant_ground",
                                                     pair="compliant_ground+transducer_dynamics", pair_reduced_chi2=4.57,
                                                     limit=_run.PARTIAL_IF_REDUCED_CHI2, delta_bic=-1.69e5,
                                                     gains={"c1->c2": 0.12, "c2->c1": 0.05}))
    other = _run.Note("pairs", "pair_not_reproducible", dict(pair="compliant_ground+transducer_resonance", delta_bic=-2e5,
                                                             gains={"c1->c2": -0.1}))
    assert _run.Diagnosis.tentative.fget(SimpleNamespace(notes=[other], withdrawn={})) is None
    tentative = _run.Diagnosis.tentative.fget(SimpleNamespace(notes=[other, note], withdrawn={}))
    assert tentative["pair"] == "compliant_ground+transducer_dynamics" and tentative["pair_reduced_chi2"] == 4.57
    diag = SimpleNamespace(finding=single.label, ranking=[base, single], combination=[single], n_residuals=n,
                           heldout_by_channel={}, explained=_run.explained(base.chi2, single.chi2, n), quasi_static_check={},
                           winner_values={}, winner_std_error={}, damper_sets={}, baseline_sets={}, tentative=tentative)
    diag.partial = diag.explained["partial"]
    text = "\n".join(_report.finding_lines(diag))
    assert text.startswith("## Finding\n\n**compliant_ground**")
    assert "A tentative second effect**: compliant_ground+transducer_dynamics lowers chi2/N from 7.17 to 4.57" in text
    assert "it is not named" in text and "A partial finding" in text
    sentence = str(note)
    assert "still leaves chi2/N above 2" in sentence and "form error of compliant_ground" in sentence
    assert "c1->c2 12.0 %" in sentence


def test_the_baseline_errors_add_with_their_correlation_within_a_damper():
    """``propagated_variance``: ``diag(G R G^T)``, ``R`` block-diagonal over the dampers; without a
    correlation (or for a pair the table does not name) the variances add; fully correlated columns add
    as amplitudes, anti-correlated ones cancel; another damper's columns never mix in."""
    g = np.array([[1.0, 2.0, 3.0], [0.5, -0.5, 1.0]])
    labels = [(1, "air_content"), (1, "liquid_bulk_modulus_Pa"), (2, "air_content")]
    np.testing.assert_allclose(S.propagated_variance(g, labels), np.sum(g * g, axis=1), rtol=1e-14)

    def corr(rho):
        return {1: {"names": ["liquid_bulk_modulus_Pa", "air_content", "bulk_modulus_slope"],
                    "matrix": [[1.0, rho, 0.3], [rho, 1.0, 0.2], [0.3, 0.2, 1.0]]},
                2: {"names": ["air_content"], "matrix": [[1.0]]}}

    np.testing.assert_allclose(S.propagated_variance(g, labels, corr(1.0)), [(1 + 2) ** 2 + 9, 0.0 + 1.0], rtol=1e-14)
    np.testing.assert_allclose(S.propagated_variance(g, labels, corr(-1.0)), [(1 - 2) ** 2 + 9, 1.0 ** 2 + 1.0], rtol=1e-14)
    half = S.propagated_variance(g, labels, corr(0.5))
    np.testing.assert_allclose(half, [1 + 4 + 2 * 0.5 * 2 + 9, 0.25 + 0.25 - 2 * 0.5 * 0.25 + 1], rtol=1e-14)


def test_a_baseline_correlation_table_is_read_and_a_malformed_one_named(tmp_path):
    """``baseline_correlations_of`` reads ``[lsdjax.correlation.damper_N]`` from a params file; a table
    that is not square, names a parameter lsdjax does not identify, or holds an entry beyond 1 is an
    error naming the table; a file without one gives None."""
    import copy
    import dataclasses

    import pytest

    from lsdjax.diagnose._api import baseline_correlations_of
    from lsdjax.errors import LsdjaxError
    from lsdjax.params import default_config_path, load_parameter_set, save_parameter_set

    base = load_parameter_set(default_config_path())
    assert baseline_correlations_of(base) is None

    def with_table(table, name):
        extra = copy.deepcopy(base.extra or {})
        extra.setdefault("lsdjax", {})["correlation"] = table
        save_parameter_set(dataclasses.replace(base, extra=extra), tmp_path / name)
        return tmp_path / name

    good = with_table({"damper_2": {"names": ["air_content", "bulk_modulus_slope"], "matrix": [[1.0, -0.8], [-0.8, 1.0]]}},
                      "good.toml")
    assert baseline_correlations_of(good) == {2: {"names": ["air_content", "bulk_modulus_slope"],
                                                  "matrix": [[1.0, -0.8], [-0.8, 1.0]]}}
    for i, (table, needle) in enumerate([
        ({"damper_1": {"names": ["air_content"], "matrix": [[1.0, 0.2]]}}, "must be 1 x 1"),
        ({"damper_1": {"names": ["warp_factor"], "matrix": [[1.0]]}}, "warp_factor"),
        ({"damper_1": {"names": ["air_content", "bulk_modulus_slope"], "matrix": [[1.0, 1.5], [1.5, 1.0]]}}, "[-1, 1]"),
        ({"damper_1": {"matrix": [[1.0]]}}, "needs 'names'"),
    ]):
        with pytest.raises(LsdjaxError) as err:
            baseline_correlations_of(with_table(table, f"bad{i}.toml"))
        assert "[lsdjax.correlation.damper_1]" in str(err.value) and needle in str(err.value), str(err.value)
