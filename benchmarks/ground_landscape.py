"""Chi-square of the compliant-ground family at chosen points, on a Hunt-Crossley ground campaign.

Run by hand:
    python benchmarks/ground_landscape.py CASE BASELINE_PARAMS K,D,R [K,D,R ...]

CASE is ``mild`` or ``sand`` (the second ground forms of ``benchmarks/catalogue_spread.py``); the
campaign (seed 31) is made in ``/tmp/lsdjax_ground_landscape/CASE`` on first use.  Each ``K,D,R`` is a
(stiffness_factor, damping_factor, exponent_ratio) of ``compliant_ground``, evaluated with the baseline
damper sets and a Cd scale of 1, all in one batched evaluation; the paper's ground (1,1,1) comes first.
Prints chi2/N in total and each channel's share of it.
"""
import sys
from pathlib import Path

import lsdjax  # noqa: F401  (float64)
from catalogue_spread import HuntCrossleyGround
from lsdjax.catalogue import CATALOGUE
from lsdjax.data import load_dataset
from lsdjax.diagnose import _problem as P, _select as S
from lsdjax.params import IDENTIFIED, DamperParams, default_config_path, load_parameter_set
from lsdjax.synth import make_campaign

case, baseline = sys.argv[1], Path(sys.argv[2])
effect = {"sand": HuntCrossleyGround(), "mild": HuntCrossleyGround(stiffness_N_m=2.0e7, exponent=1.4, alpha_s_m=0.5)}[case]
camp = Path("/tmp/lsdjax_ground_landscape") / case
if not camp.exists():
    camp.parent.mkdir(parents=True, exist_ok=True)
    make_campaign(camp, seed=31, landing_effects=(effect,))
ds = load_dataset(camp)
base = load_parameter_set(default_config_path()).parameters("mean")
bset = load_parameter_set(baseline)
legs = sorted({d for t in ds.drops() for d in t.stroke_m})
pbl = {d: base.replace(damper=DamperParams(**{k: float(getattr(bset.dampers[d], k)) for k in IDENTIFIED})) for d in legs}
records = P.drop_records(ds, legs)
name = "compliant_ground"
layout, width = P.Layout.of([name]), 1 + len(CATALOGUE[name].fit)
trials = [(1.0, 1.0, 1.0)] + [tuple(float(x) for x in a.split(",")) for a in sys.argv[3:]]
rows = [((name,), layout.member((name,), width, {"cd_scale": 1.0, f"{name}.stiffness_factor": k, f"{name}.damping_factor": d,
                                                  f"{name}.exponent_ratio": r})[4]) for k, d, r in trials]
models, ok = S.evaluate(layout, rows, P.make_data(records, pbl), width)
for (k, d, r), m, o in zip(trials, models, ok):
    ch = S.chi2_of(m, records)
    n = records.n_residuals
    print(f"stiffness {k:g} damping {d:g} exponent ratio {r:g}: ok={o} chi2/N {sum(ch.values()) / n:.3f} ("
          + ", ".join(f"{c} {x / n:.2f}" for c, x in ch.items()) + ")")
