"""The quasi-static tests carried along (``lsdjax.diagnose._carry``): a candidate the quasi-static tests
see re-identifies the quasi-static parameters along its own parameter.

On the bundled campaign's quasi-static tests (the paper's Table 4 dampers, rigid walls), starting
from the paper's sets: the quasi-static tests reject a wall that the stiff liquid cannot absorb
(the path's chi-square rises from the noise floor); the interpolated path agrees with a direct
refit between its knots; and members that do not free the candidate keep their damper sets bit
for bit.  (The absorbed case, a wall campaign whose baseline took a soft liquid, is measured in
docs/diagnose.md.)
"""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lsdjax.catalogue import CATALOGUE
from lsdjax.data import load_dataset
from lsdjax.diagnose import _carry as C
from lsdjax.diagnose import _problem as P
from lsdjax.diagnose._locate import noise_rms
from lsdjax.diagnose._qs_refits import qs_refits
from lsdjax.fit import qs_curves
from lsdjax.systems import DamperModel
from lsdjax.params import IDENTIFIED, DamperParams

# a full fit or diagnosis each: CI runs them, the fast tier (-m "not slow") skips them
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
LEGS = [1, 2, 3, 4]
Q = "liquid_bulk_modulus_Pa"


@pytest.fixture(scope="module")
def setup(paper_set):
    dataset = load_dataset(ROOT / "data" / "synthetic-campaign")
    base = paper_set.parameters("mean")
    sets = {d: {k: float(getattr(p, k)) for k in IDENTIFIED} for d, p in paper_set.dampers.items()}
    carry = C.profile(dataset, LEGS, base, sets, "wall_compliance")
    return dataset, base, sets, carry


def test_the_quasi_static_tests_bound_a_wall_the_liquid_cannot_absorb(setup):
    """Rigid walls and a stiff liquid (Table 4: B = 974 MPa, C_B = 12): the refitted liquid cannot
    mimic a wall of 2.7e-10 1/Pa (C_B runs to its bound 40 by 5.3e-10), so the quasi-static tests alone
    reject it; the path's chi-square rises monotonically from the noise floor at the paper's model."""
    _, _, sets, carry = setup
    knots = np.asarray(carry.knots)
    per = np.asarray(carry.qs_chi2_knots) / carry.n_qs
    assert knots[0] == 0.0 and carry.candidate == "wall_compliance" and len(knots) == C.CARRY_KNOTS
    assert abs(per[0] - 1.0) < 0.1, per  # the paper's model at the noise floor of the rigid-wall campaign
    assert np.all(np.diff(per) > 0), per
    k = int(np.searchsorted(knots, 2.5e-10))  # the first knot past 2.5e-10 1/Pa (2.9e-10)
    assert per[k] - per[0] > 1.0 and per[-1] > 100.0, per
    # the residual the fits carry: its square is the chi-square above the path's lowest, plus 1
    assert float(C.qs_residual(carry, 0.0, np)) == pytest.approx(1.0)
    assert float(C.qs_residual(carry, knots[2], np)) ** 2 == pytest.approx(carry.qs_chi2_knots[2] - carry.qs_chi2_knots[0] + 1.0)
    assert carry.qs_delta_chi2(knots[1]) == pytest.approx(carry.qs_chi2_knots[1] - carry.qs_chi2_knots[0])


def test_the_interpolated_path_agrees_with_a_direct_refit(setup):
    dataset, base, sets, carry = setup
    v = 0.5 * (carry.knots[1] + carry.knots[2])  # between two knots, a steel wall's 8e-11 1/Pa
    wall = CATALOGUE["wall_compliance"]
    direct = qs_refits(dataset, LEGS, base, sets, wall.module, "wall_compliance_per_Pa", [0.0, 0.5 * v, v])
    at = carry.sets_at(v, sets)
    for d in LEGS:
        # relative to the refit at neutral (the carry's own reference): the paper's sets are not this campaign's optimum
        shift_direct = direct[-1][d][0][Q] / direct[0][d][0][Q]
        shift_carry = at[d][Q] / carry.sets_at(0.0, sets)[d][Q]
        assert carry.neutral[d][Q] == pytest.approx(direct[0][d][0][Q], rel=1e-9)  # the reference the shifts start from
        assert abs(shift_carry / shift_direct - 1.0) < 2e-3, (d, shift_carry, shift_direct)
    # what matters is the quasi-static fit: the interpolated sets fit the tests as well as the direct refit
    model = DamperModel(effects=DamperModel().effects + (wall.make({"wall_compliance_per_Pa": v}),))
    curves = qs_curves(dataset, LEGS, base, at, model=model)
    chi_interp = sum(float(np.sum(((m - f) / noise_rms(f)) ** 2)) for _, f, m in curves.values()) / carry.n_qs
    chi_direct = sum(sse / noise_rms(curves[d][1]) ** 2 for d, (_, sse, *_r) in direct[-1].items()) / carry.n_qs
    assert abs(chi_interp - chi_direct) < 5e-3, (chi_interp, chi_direct)


def test_members_that_do_not_free_it_keep_their_sets(setup, paper_set):
    _, base, sets, carry = setup
    layout = P.Layout.of(["body_flexibility", "wall_compliance"], carry=[carry])
    assert P.Layout.of(["body_flexibility"], carry=[carry]).carry == ()  # only the candidates it names
    legs = P.stack([base.replace(damper=DamperParams(**sets[d])) for d in LEGS])
    arrays = {carry.candidate: carry.arrays()}
    theta = jnp.asarray(layout.neutral())
    same = P.carried(layout, theta, legs, arrays)
    for q in carry.names:
        assert np.array_equal(np.asarray(getattr(same.damper, q)), np.asarray(getattr(legs.damper, q))), q
    v = 6.0e-10
    theta = theta.at[layout.index("wall_compliance", "wall_compliance_per_Pa")].set(v)
    moved = P.carried(layout, theta, legs, arrays)
    at = carry.sets_at(v, sets)
    for i, d in enumerate(LEGS):
        assert float(moved.damper.liquid_bulk_modulus_Pa[i]) == pytest.approx(at[d][Q], rel=1e-12)
        assert at[d][Q] > 1.2 * sets[d][Q]
    # the carry's numbers are data, not constants of the compiled program: another campaign's carry
    # (here: the same path, twice as far) reuses it (as constants they cost ~90 s of compilation per campaign)
    other = dataclasses.replace(carry, coef=C._tuples(2.0 * np.asarray(carry.coef)))
    f = jax.jit(lambda th, lg, c: P.carried(layout, th, lg, c).damper.liquid_bulk_modulus_Pa)
    b1 = np.asarray(f(theta, legs, arrays))
    b2 = np.asarray(f(theta, legs, {carry.candidate: other.arrays()}))
    assert f._cache_size() == 1
    assert np.allclose(np.log(b2 / [sets[d][Q] for d in LEGS]), 2.0 * np.log(b1 / [sets[d][Q] for d in LEGS]), rtol=1e-12)


def test_every_member_starts_from_the_carry_reference_whatever_the_given_sets():
    """With the quasi-static tests carried, each damper's quasi-static parameters are the campaign's own
    refit at neutral (the carry's shifts are relative to it), the discharge coefficient kept; the
    quasi-static chi2/N the diagnosis reports (and warns on) for given sets measures how far off they were."""
    from types import SimpleNamespace

    from lsdjax.diagnose._run import quasi_static_chi2, quasi_static_reference

    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 1.0, 4000)
    signal = 1e3 * np.sin(2 * np.pi * t)
    measured = signal + rng.normal(0.0, 5.0, t.size)
    assert 0.9 < quasi_static_chi2([SimpleNamespace(measured=measured, model=signal)]) < 1.1
    assert 7.0 < quasi_static_chi2([SimpleNamespace(measured=measured, model=1.02 * signal)]) < 11.0  # 2 % softer
    given = {1: {"liquid_bulk_modulus_Pa": 8.5e9, "bulk_modulus_slope": 3.0, "discharge_coefficient": 0.65},
             2: {"liquid_bulk_modulus_Pa": 9.0e9, "bulk_modulus_slope": 4.0, "discharge_coefficient": 0.66}}
    carry = SimpleNamespace(neutral={1: {"liquid_bulk_modulus_Pa": 9.7e8, "bulk_modulus_slope": 12.0}})  # damper 2: no test
    ref = quasi_static_reference(given, [carry])
    assert ref[1] == {"liquid_bulk_modulus_Pa": 9.7e8, "bulk_modulus_slope": 12.0, "discharge_coefficient": 0.65}
    assert ref[2] == given[2] and given[1]["liquid_bulk_modulus_Pa"] == 8.5e9  # the given sets are not modified
    assert quasi_static_reference(given, []) == given
