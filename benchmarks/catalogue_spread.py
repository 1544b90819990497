"""The catalogue search on effects spread over their ranges, and on effect forms the catalogue does not have.

    python benchmarks/catalogue_spread.py --out DIR [--cases a,b,...] [--seeds 31,32] [--baseline params.toml]
    python benchmarks/catalogue_spread.py --out DIR[,DIR2,...] --table | --confusion

Each case conceals one effect in a synthetic campaign (``lsdjax.synth``, default white noise) and
diagnoses it with every catalogue candidate (``--learn never``: the catalogue path only).  Two kinds:

* catalogue forms at values away from the catalogue's own concealment ranges (a body mode at 22 or
  60 Hz with damping ratio 0.02-0.05, grounds much softer and more damped than the paper's, a
  second-order force transducer, a lag on the force transducers only);
* second forms, written here as test effects and never added to the catalogue: a Hunt-Crossley
  soft ground (``F = k d^n (1 + alpha d')``) in place of the paper's ground law, and a body mode
  whose spring hardens with the cube of its deflection.

A finding is *right* when it names the concealed effect's family (``FAMILY``); for catalogue
forms the fitted parameters are compared with the truth (value, standard error, z).  Results go
to ``DIR/results.json`` (finished runs are skipped on a rerun); ``--table`` prints the markdown.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path
from typing import ClassVar

import jax.numpy as jnp

import lsdjax  # noqa: F401  (float64)
from lsdjax.physics import Effect, smooth
from lsdjax.physics.body_flexibility import BodyMode

FAMILY = {"body_flexibility": "body", "second_body_mode": "body", "compliant_ground": "ground",
          "transducer_dynamics": "sensors", "transducer_resonance": "sensors", "strut_compliance": "strut",
          "main_joint_freeplay": "freeplay", "aux_joint_freeplay": "freeplay", "asymmetric_landing": "tilt",
          "reynolds_discharge": "orifice", "air_release": "air", "wall_compliance": "wall", "oil_heating": "oil",
          "viscous_seal_friction": "seal", "none": "none"}


class HuntCrossleyGround(Effect):
    """Test effect (a second ground form): the footpad's normal force ``k d^n (1 + alpha d')`` (Hunt and
    Crossley's law, damping proportional to the spring force) in place of the paper's eq 36.

    Named ``ground_contact``, so :func:`lsdjax.synth.simulate_campaign` puts it in the paper's ground
    contact's place: the ground friction after it sees this law's normal force, as on a real pad."""

    stiffness_N_m: float = 2.0e6
    exponent: float = 1.3
    alpha_s_m: float = 2.0

    name: ClassVar[str] = "ground_contact"
    equations: ClassVar[str] = "test effect (replaces eq 36)"
    ports: ClassVar[tuple[str, ...]] = ("ground_normal_N",)

    def __call__(self, ctx, state, params):
        w = params.smoothing
        depth = smooth.positive_part(ctx["penetration_m"], w.contact_width_m)
        spring = self.stiffness_N_m * depth**self.exponent
        return {"ground_normal_N": smooth.ramp(spring * (1.0 + self.alpha_s_m * ctx["penetration_rate_m_s"]), w.contact_force_width_N)}, state


class HardeningBodyMode(BodyMode):
    """Test effect (a second body-mode form): the modal spring hardens, ``w^2 x (1 + (x / x_ref)^2)``."""

    reference_m: float = 2.0e-4

    name: ClassVar[str] = "hardening_body_mode"

    def _spring(self, ctx, state):
        w = 2.0 * jnp.pi * self.frequency_hz
        x = state[0] - ctx["body_y_m"]
        return w * w * x * (1.0 + (x / self.reference_m) ** 2) + 2.0 * self.damping_ratio * w * (state[1] - ctx["body_v_m_s"])


class BushingAuxFreeplay(Effect):
    """Test effect (a second dead-band form): the aux joint's clearance taken up through an elastomer
    bushing, gradually, ``s_eff = s - (g/2) tanh(2 s / g)``: stiffness zero at the free length, full
    beyond about the gap (the catalogue's law switches within 10 um)."""

    gap_m: float = 2.0e-3

    name: ClassVar[str] = "bushing_aux_freeplay"
    equations: ClassVar[str] = "test effect"
    ports: ClassVar[tuple[str, ...]] = ("aux_stroke_m", "aux_velocity_m_s")

    def modify(self, ctx, state, params):
        half = 0.5 * self.gap_m
        u = jnp.tanh(ctx["aux_stroke_m"] / half)
        return {"aux_stroke_m": -half * u, "aux_velocity_m_s": -(1.0 - u * u) * ctx["aux_velocity_m_s"]}


class FilmSealDrag(Effect):
    """Test effect (a second seal-drag form): a drag growing as the square root of the stroke rate,
    ``F = c sqrt(|v| v_0) sign(v)`` (a film that thins as it speeds up), reaching ``c v_0`` at ``v_0``;
    smoothed below 1 mm/s (the catalogue's drag is linear, ``c_v v``)."""

    coefficient_N_s_m: float = 700.0
    reference_m_s: float = 0.5

    name: ClassVar[str] = "film_seal_drag"
    where: ClassVar[str] = "damper"
    equations: ClassVar[str] = "test effect"
    ports: ClassVar[tuple[str, ...]] = ("damper_force_N", "friction_force_N")

    def __call__(self, ctx, state, params):
        v = ctx["velocity_m_s"]
        f = self.coefficient_N_s_m * v * jnp.sqrt(self.reference_m_s) / (v * v + 1.0e-6) ** 0.25
        return {"damper_force_N": f, "friction_force_N": f}, state


# name -> (concealed catalogue effects, test effects, family); a test effect acts in the damper when it
# says so (``where = "damper"``), else in the landing
CASES = {
    "body_60hz": ({"body_flexibility": {"mass_fraction": 0.35, "frequency_hz": 60.0, "damping_ratio": 0.02}}, (), "body"),
    "body_22hz": ({"body_flexibility": {"mass_fraction": 0.12, "frequency_hz": 22.0, "damping_ratio": 0.05}}, (), "body"),
    "ground_soft_damped": ({"compliant_ground": {"stiffness_factor": 0.005, "damping_factor": 8.0}}, (), "ground"),
    "ground_exponent": ({"compliant_ground": {"stiffness_factor": 0.03, "damping_factor": 3.0, "exponent_ratio": 1.3}}, (), "ground"),
    "force_resonance": ({"transducer_resonance": {"force_period_s": 3.0e-4, "force_damping_ratio": 0.15}}, (), "sensors"),
    "force_lag": ({"transducer_dynamics": {"force_lag_s": 1.5e-3}}, (), "sensors"),
    "hunt_crossley": (None, (HuntCrossleyGround(),), "ground"),  # sand: 8.5 mm under the static load (the paper's pad 1.2 mm)
    "hunt_crossley_mild": (None, (HuntCrossleyGround(stiffness_N_m=2.0e7, exponent=1.4, alpha_s_m=0.5),), "ground"),  # 2.3 mm
    "hardening_mode": (None, (HardeningBodyMode(mass_fraction=0.25, frequency_hz=45.0, damping_ratio=0.03),), "body"),
    "none": (None, (), "none"),
    "bushing_aux": (None, (BushingAuxFreeplay(),), "freeplay"),
    "film_seal": (None, (FilmSealDrag(),), "seal"),
    # every other family at an end of its concealment range (or beyond it)
    "body_80hz": ({"body_flexibility": {"mass_fraction": 0.4, "frequency_hz": 80.0, "damping_ratio": 0.03}}, (), "body"),
    "strut_high": ({"strut_compliance": {"compliance_m_N": 1.0e-6}}, (), "strut"),
    "strut_low": ({"strut_compliance": {"compliance_m_N": 3.0e-7}}, (), "strut"),
    "main_freeplay_low": ({"main_joint_freeplay": {"gap_m": 0.7e-3}}, (), "freeplay"),
    "aux_freeplay_high": ({"aux_joint_freeplay": {"gap_m": 3.0e-3}}, (), "freeplay"),
    "tilt": ({"asymmetric_landing": {"tilt_x_m": 0.012, "tilt_y_m": -0.004}}, (), "tilt"),
    "reynolds_low": ({"reynolds_discharge": {"transition_reynolds": 800.0}}, (), "orifice"),
    "reynolds_high": ({"reynolds_discharge": {"transition_reynolds": 3000.0}}, (), "orifice"),
    "air_low": ({"air_release": {"rate_per_s": 30.0}}, (), "air"),
    "air_high": ({"air_release": {"rate_per_s": 150.0}}, (), "air"),
    "wall_low": ({"wall_compliance": {"wall_compliance_per_Pa": 4.0e-10}}, (), "wall"),
    "wall_high": ({"wall_compliance": {"wall_compliance_per_Pa": 1.2e-9}}, (), "wall"),
    "seal_low": ({"viscous_seal_friction": {"viscous_coefficient_N_s_m": 300.0}}, (), "seal"),
    "seal_high": ({"viscous_seal_friction": {"viscous_coefficient_N_s_m": 1000.0}}, (), "seal"),
}


def family(finding: str) -> set:
    return {FAMILY.get(f, f) for f in finding.split("+")}


def run(case: str, seed: int, out: Path, baseline) -> dict:
    from lsdjax.diagnose.__main__ import main as diagnose
    from lsdjax.synth import make_campaign

    conceal, landing, fam = CASES[case]
    camp = out / f"{case}-{seed}" / "campaign"
    camp.parent.mkdir(parents=True, exist_ok=True)
    damper = tuple(e for e in landing if getattr(e, "where", "landing") == "damper")
    make_campaign(camp, seed=seed, conceal=conceal, damper_effects=damper,
                  landing_effects=tuple(e for e in landing if e not in damper), overwrite=True)
    t = time.perf_counter()
    argv = ["--data", str(camp), "--out", str(camp.parent / "diagnosis"), "--learn", "never"]
    rc = diagnose(argv + (["--baseline", str(baseline)] if baseline else []))
    wall = time.perf_counter() - t
    doc = tomllib.loads((camp.parent / "diagnosis" / "diagnosis.toml").read_text()) if rc == 0 else {}
    finding = doc.get("finding", f"error rc={rc}")
    model = doc.get("model", {})
    vals, se = model.get("parameters", {}), model.get("std_error", {})
    recovered = {}
    for name, params in (conceal or {}).items():
        for p, truth in params.items():
            key = f"{name}.{p}"
            if key in vals:
                recovered[key] = {"value": vals[key], "se": se.get(key), "truth": truth,
                                  "z": (vals[key] - truth) / se[key] if se.get(key) else None}
    rank = doc.get("ranking", [])
    return {"case": case, "seed": seed, "family": fam, "finding": finding, "right": fam in family(finding) and
            (fam != "none" or finding == "none"), "only": family(finding) == {fam}, "recovered": recovered, "wall_s": wall,
            "ranking": [(r["label"], r.get("delta_bic"), r.get("spoils_channels", [])) for r in rank[:5]]}


def table(results: list) -> str:
    lines = ["| case | seed | family | found | right | recovered (z against the truth) | best five by delta BIC | wall s |",
             "|---|---|---|---|---|---|---|---|"]
    for r in results:
        rec = "; ".join(f"{k.split('.', 1)[1]} {v['value']:.4g} ± {v['se'] or float('nan'):.2g} ({v['truth']:.4g}, "
                        f"z {v['z'] if v['z'] is not None else float('nan'):+.1f})" for k, v in r["recovered"].items()) or "-"
        best = ", ".join(f"{lab} {d:.0f}" + (" (spoils " + "/".join(s) + ")" if s else "") for lab, d, s in r["ranking"][1:])
        right = "yes" if r["right"] and r["only"] else ("family, with another" if r["right"] else "no")
        lines.append(f"| {r['case']} | {r['seed']} | {r['family']} | {r['finding']} | {right} | {rec} | {best} | {r['wall_s']:.0f} |")
    return "\n".join(lines)


def confusion(results: list) -> str:
    """The concealed family (rows) against the families found (columns; a pair counts in each of its
    families), over the finished runs."""
    rows = sorted({r["family"] for r in results})
    found = [sorted(family(r["finding"])) for r in results]
    cols = sorted({f for fs in found for f in fs} | set(rows))
    lines = ["| concealed \\ found | " + " | ".join(cols) + " | runs | right alone |", "|---|" + "---|" * (len(cols) + 2)]
    for fam in rows:
        mine = [(r, fs) for r, fs in zip(results, found) if r["family"] == fam]
        cells = [str(sum(c in fs for _, fs in mine)) for c in cols]
        alone = sum(fs == [fam] for _, fs in mine)
        lines.append(f"| {fam} | " + " | ".join(cells) + f" | {len(mine)} | {alone} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--seeds", default="31")
    ap.add_argument("--baseline", default=None)
    ap.add_argument("--table", action="store_true", help="print the table of the finished runs and exit")
    ap.add_argument("--confusion", action="store_true", help="print the families' confusion matrix of the finished runs and exit")
    args = ap.parse_args(argv)
    if args.table or args.confusion:  # --out may list several result folders, comma-separated
        merged = {}  # a (case, seed) run in a later folder replaces an earlier one's
        for d in args.out.split(","):
            if (Path(d) / "results.json").exists():
                merged.update({(r["case"], r["seed"]): r for r in json.loads((Path(d) / "results.json").read_text())})
        results = list(merged.values())
        print(table(results) if args.table else confusion(results))
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "results.json"
    results = json.loads(path.read_text()) if path.exists() else []
    done = {(r["case"], r["seed"]) for r in results}
    for case in args.cases.split(","):
        if case not in CASES:
            raise SystemExit(f"--cases: unknown case {case!r}; known: {', '.join(CASES)}")
        for seed in (int(s) for s in args.seeds.split(",")):
            if (case, seed) in done:
                continue
            results.append(run(case, seed, out, args.baseline))
            path.write_text(json.dumps(results, indent=1))
            r = results[-1]
            print(f"{case} seed {seed}: found {r['finding']} ({'right' if r['right'] else 'WRONG'}, {r['wall_s']:.0f} s)", flush=True)
    print(table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
