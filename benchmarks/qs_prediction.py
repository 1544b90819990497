"""What the quasi-static tests say about each damper-side candidate of a diagnosis.

    python benchmarks/qs_prediction.py CAMPAIGN DIAGNOSIS_DIR BASELINE_PARAMS

Every damper-side candidate of ``DIAGNOSIS_DIR/diagnosis.toml``'s ranking predicts the
campaign's quasi-static tests: the baseline damper sets of ``BASELINE_PARAMS`` (the Cd scale
of the candidate's fit applied) with the candidate effect added at its fitted values, through
the reduced quasi-static model of ``lsdjax.fit``.  Prints chi2/N against the noise estimated
from each record, with and without the effect.  (Landing-side candidates do not act on a
quasi-static test: the machine drives the damper alone.)
"""

import sys
import tomllib
from pathlib import Path

import numpy as np

import lsdjax  # noqa: F401  (float64)
from lsdjax.catalogue import CATALOGUE
from lsdjax.data import load_dataset
from lsdjax.diagnose._locate import noise_rms
from lsdjax.fit import qs_curves
from lsdjax.params import IDENTIFIED, default_config_path, load_parameter_set
from lsdjax.systems import DamperModel


def main(argv=None) -> int:
    camp, diag, baseline = (Path(a) for a in (argv or sys.argv[1:]))
    ds = load_dataset(camp)
    base = load_parameter_set(default_config_path()).parameters("mean")
    sets = {d: {k: float(getattr(p, k)) for k in IDENTIFIED} for d, p in load_parameter_set(baseline).dampers.items()}
    legs = sorted(t.damper for t in ds.quasi_static())
    doc = tomllib.loads((diag / "diagnosis.toml").read_text())
    print(f"finding: {doc['finding']}")

    def chi2(model, cd):
        scaled = {d: dict(v, discharge_coefficient=v["discharge_coefficient"] * cd) for d, v in sets.items()}
        curves = qs_curves(ds, legs, base, scaled, model=model)
        n = sum(len(c[1]) for c in curves.values())
        return sum(float(np.sum(((mod - meas) / noise_rms(meas)) ** 2)) for _, meas, mod in curves.values()) / n

    for r in doc["ranking"][1:]:
        name = r["label"]
        if "+" in name or CATALOGUE[name].where != "damper":
            continue
        vals = {k.split(".", 1)[1]: v for k, v in r["parameters"].items() if k.startswith(name + ".")}
        cd = r["parameters"]["cd_scale"]
        with_effect = chi2(DamperModel(effects=DamperModel().effects + (CATALOGUE[name].make(vals),)), cd)
        print(f"{name:24s} delta BIC {r['delta_bic']:14.1f}  quasi-static chi2/N {with_effect:.4f} with the effect, "
              f"{chi2(DamperModel(), cd):.4f} without  {vals}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
