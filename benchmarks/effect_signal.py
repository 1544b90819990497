"""How visible a concealed effect is: its noise-free signal against the campaign's noise.

    python benchmarks/effect_signal.py CAMPAIGN [CAMPAIGN ...]

For a synthetic campaign made by ``lsdjax.synth`` (it reads the campaign's ``truth.toml``,
as grading tools may; ``lsdjax.diagnose`` never does), the drops are simulated without noise
twice, with the concealed effects and without them, and the difference is summed as a
chi-square under the campaign's own noise levels (every drop channel, as the diagnosis's
misfit: stroke, main and aux force per leg, and the body acceleration, the legs' mean):
``sum(((with - without) / sigma)**2)``.  That is what the best possible fit of the effect
could gain over the paper's model if nothing else (the Cd scale) absorbed any of it: an
upper bound.  Below the diagnosis's threshold (``delta BIC < -50``, i.e. a gain above
``50 + k ln N``) no method with this noise can name the effect, and "none" is the right
answer.
"""

import sys
import tomllib
from pathlib import Path

import numpy as np

import lsdjax  # noqa: F401  (float64)
from lsdjax.params import default_config_path, load_parameter_set
from lsdjax.synth import simulate_campaign


def signal_chi2(campaign: Path) -> tuple[dict, float, dict]:
    truth = tomllib.loads((campaign / "truth.toml").read_text())
    effects = {e["name"]: e["parameters"] for e in truth.get("effects", []) if e.get("catalogue")}
    noise = truth["noise_rms"]
    pset = load_parameter_set(default_config_path())
    legs = [int(x) for x in truth["legs"]]
    runs = [simulate_campaign(pset, legs, quasi_static=False, conceal=c)[0] for c in (effects, {})]
    per = {}
    for a, b in zip(*runs):
        for ch, sig in (("stroke_m", noise["stroke_m"]), ("main_force_N", noise["force_N"]), ("aux_force_N", noise["force_N"])):
            per[ch] = per.get(ch, 0.0) + sum(float(np.sum(((getattr(a, ch)[k] - getattr(b, ch)[k]) / sig) ** 2)) for k in getattr(a, ch))
        per["accel_m_s2"] = per.get("accel_m_s2", 0.0) + float(np.sum(((a.accel_m_s2 - b.accel_m_s2) / noise["accel_m_s2"]) ** 2))
    return effects, sum(per.values()), per


def main(argv=None) -> int:
    for path in (Path(a) for a in (argv or sys.argv[1:])):
        effects, total, per = signal_chi2(path)
        print(f"{path}: {effects}\n  signal chi-square {total:.1f} (" + ", ".join(f"{k} {v:.1f}" for k, v in per.items()) + ")")
    return 0


if __name__ == "__main__":
    sys.exit(main())
