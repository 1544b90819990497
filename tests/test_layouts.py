"""The diagnosis's parameter layouts cut to the members a stage fits (:meth:`lsdjax.diagnose._problem.Layout.restricted`).

The held-out, pair and polishing fits run in a layout of only their members' candidates, at the width those
members need; the values move between layouts by name, and the model a member evaluates must not depend on
which layout holds it."""

from pathlib import Path

import numpy as np
import pytest

from lsdjax.diagnose import _problem as P
from lsdjax.diagnose import _select as S
from lsdjax.diagnose._carry import CarrySpec

ROOT = Path(__file__).resolve().parents[1]
BUNDLED = ROOT / "data" / "synthetic-campaign"
WALL = CarrySpec("wall_compliance", "wall_compliance_per_Pa", ("bulk_modulus_Pa",))


def test_a_restricted_layout_keeps_order_freed_carries_and_leg_factors():
    full = P.Layout.of(["body_flexibility", "strut_compliance", "air_release", "wall_compliance"], leg_cd=3, carry=[WALL])
    cut = full.restricted([(), ("air_release",), ("strut_compliance", "air_release")])
    # the screen's order and legs' factors; a carried candidate no member frees is left out, one freed is kept with its carry
    assert cut.candidates == ("strut_compliance", "air_release") and cut.carry == () and cut.leg_cd == 3
    kept = full.restricted([("wall_compliance",)])
    assert kept.candidates == ("wall_compliance",) and kept.carry == (WALL,)
    assert cut.restricted([("air_release",)], leg_cd=0).leg_cd == 0
    # width: the Cd scale, the widest member's parameters, the legs' factors
    assert cut.width_of([(), ("air_release",), ("strut_compliance", "air_release")]) == 1 + 2 + 3
    assert full.width_of([()]) == 1 + 3
    # a fit's values move between the layouts by name
    theta = full.neutral()
    theta[0] = 1.07
    theta[full.index("air_release", "rate_per_s")] = 12.5
    starts = full.starts_of(theta, ("air_release",))
    assert starts == {"cd_scale": 1.07, "air_release.rate_per_s": 12.5}
    idx, lo, hi, log, u0, k = cut.member(("air_release",), cut.width_of([("air_release",)]), starts)
    assert k == 1 + 1 + 3 and list(idx[:2]) == [0, cut.index("air_release", "rate_per_s")]
    back = P.to_physical(u0[:k], lo[:k], hi[:k], log[:k])
    assert float(back[0]) == pytest.approx(1.07, rel=1e-9) and float(back[1]) == pytest.approx(12.5, rel=1e-9)
    with pytest.raises(ValueError, match="oil_heating"):
        full.restricted([("oil_heating",)])


@pytest.mark.slow
def test_a_member_evaluates_the_same_model_in_the_whole_and_in_a_cut_layout():
    """The same member at the same values, evaluated in a wider layout at its width and in the layout cut to
    it at its own: the channels agree to the default solver's accuracy (1e-3 of a channel's peak, the bound
    issue 17 holds it to against a tight solution).  The other candidates sit at their neutral values; those
    with states of their own (the body mode, the oil temperature) change only the step sizes the error norm
    allows, by about 1e-4 of the force peaks (measured: RESULTS.md, twenty-third session)."""
    from lsdjax.data import load_dataset
    from lsdjax.params import default_config_path, load_parameter_set

    ds = load_dataset(BUNDLED)
    base = load_parameter_set(default_config_path()).parameters("mean")
    legs = sorted({d for t in ds.drops() for d in t.stroke_m})
    records = P.drop_records(ds, legs)
    data = P.make_data(records, {d: base for d in legs})
    full = P.Layout.of(["body_flexibility", "transducer_dynamics", "air_release", "oil_heating"])
    member = ("air_release",)
    cut = full.restricted([(), member])
    assert cut.candidates == member
    start = {"cd_scale": 1.03, "air_release.rate_per_s": 40.0}
    models = {}
    for name, lay, width in (("full", full, 5), ("cut", cut, cut.width_of([member]))):
        u = lay.member(member, width, start)[4]
        out, ok = S.evaluate(lay, [(member, u)], data, width)
        assert ok == [True]
        models[name] = out[0]
    chi2 = {k: sum(S.chi2_of(m, records).values()) for k, m in models.items()}
    for ch in P.CHANNELS:
        a, b = np.asarray(models["full"][ch]), np.asarray(models["cut"][ch])
        scale = float(np.max(np.abs(a)))
        assert float(np.max(np.abs(a - b))) <= 1e-3 * scale, ch
    assert abs(chi2["full"] - chi2["cut"]) <= 1e-4 * chi2["full"]
