"""Chi-square of one candidate along its parameter: how rugged a candidate's misfit is.

Run by hand (a campaign made with ``lsdjax.synth --conceal``, and the damper sets of an earlier fit):
    python benchmarks/candidate_landscape.py CAMPAIGN NAME PARAM VALUES CD_SCALES BASELINE_PARAMS
    e.g. python benchmarks/candidate_landscape.py /tmp/c/aux_joint_freeplay-11/campaign aux_joint_freeplay gap_m \
             0.0015,0.00151,0.00152,0.00155,0.002,0.0021 1.026 out/diagnose/baseline_params.toml
Prints chi2/N in total and per channel at every (value, Cd scale), all in one batched evaluation.
"""
import sys
from pathlib import Path
import lsdjax  # noqa: F401  (float64)
from lsdjax.data import load_dataset
from lsdjax.params import DamperParams, IDENTIFIED, load_parameter_set, default_config_path
from lsdjax.catalogue import CATALOGUE
from lsdjax.diagnose import _problem as P, _select as S
camp = Path(sys.argv[1]); name = sys.argv[2]; param = sys.argv[3]; vals = [float(x) for x in sys.argv[4].split(",")]; cds = [float(x) for x in sys.argv[5].split(",")]
ds = load_dataset(camp)
base = load_parameter_set(default_config_path()).parameters("mean")
bset = load_parameter_set(Path(sys.argv[6]))
legs = sorted({d for t in ds.drops() for d in t.stroke_m})
sets = {d: {k: float(getattr(p, k)) for k in IDENTIFIED} for d, p in bset.dampers.items()}
pbl = {d: base.replace(damper=DamperParams(**sets[d])) for d in legs}
records = P.drop_records(ds, legs)
print("N", records.n_residuals)
layout = P.Layout.of([name]); width = 1 + len(CATALOGUE[name].fit)
data = P.make_data(records, pbl)
trials = [(v, c) for c in cds for v in vals]
rows = [((name,), layout.member((name,), width, {"cd_scale": c, f"{name}.{param}": v})[4]) for v, c in trials]
models, ok = S.evaluate(layout, rows, data, width)
for (v, c), m, o in zip(trials, models, ok):
    ch = S.chi2_of(m, records)
    print(f"{param}={v:.4g} cd={c:.4f} ok={o} chi2/N={sum(ch.values())/records.n_residuals:.3f} " + " ".join(f"{k}={x/records.n_residuals:.2f}" for k, x in ch.items()))
