"""What the diagnosis never names: effects at a physically negligible size (the scoring rule, no simulation)."""

from __future__ import annotations

import numpy as np
import pytest

from lsdjax.catalogue import CATALOGUE
from lsdjax.diagnose import _problem as P
from lsdjax.diagnose import _select as S


def test_every_candidate_states_its_negligible_size_for_every_fitted_parameter():
    for name, cand in CATALOGUE.items():
        assert set(cand.negligible) == set(cand.fit), name
        assert all(v > 0 for v in cand.negligible.values()), name
        # the sizes a campaign conceals are far above negligible: a concealed effect is always nameable
        for p, (lo, hi) in cand.conceal.items():
            assert min(abs(lo - cand.neutral(p)), abs(hi - cand.neutral(p))) > 2 * cand.negligible[p] or \
                cand.negligible[p] == float("inf"), (name, p)


def test_is_negligible_needs_every_parameter_near_neutral():
    c = CATALOGUE["asymmetric_landing"]
    assert c.is_negligible({"tilt_x_m": 7.7e-6, "tilt_y_m": -2e-6})
    assert not c.is_negligible({"tilt_x_m": 7.7e-6, "tilt_y_m": 3e-3})
    b = CATALOGUE["body_flexibility"]  # the frequency and damping of a massless mode do not matter
    assert b.is_negligible({"mass_fraction": 0.003, "frequency_hz": 80.0, "damping_ratio": 0.2})


def _fit(layout, names, values, chi2):
    theta = layout.neutral().copy()
    for (c, p), v in values.items():
        theta[layout.index(c, p)] = v
    return S.MemberFit("+".join(names) or "baseline", tuple(names), 1 + sum(len(CATALOGUE[c].fit) for c in names),
                       np.zeros(1), theta, chi2, True, False, 5, np.zeros(1))


@pytest.mark.parametrize("tilt, named", [(7.7e-6, False), (2e-3, True)])
def test_a_negligible_winner_is_not_significant_however_much_it_gains(tilt, named):
    layout = P.Layout.of(["asymmetric_landing", "air_release"])
    fits = [_fit(layout, (), {}, 1e5),
            _fit(layout, ("asymmetric_landing",), {("asymmetric_landing", "tilt_x_m"): tilt}, 9e4)]
    gains = {"c1->c2": np.array([0.0, 0.3]), "c2->c1": np.array([0.0, 0.2])}
    ranking = S.score(fits, 65000, gains, [{}, {}], layout)
    s = ranking[1]
    assert s.significant is named
    assert bool(s.negligible) is (not named)
