"""Beyond the catalogue: conceal effects the catalogue does NOT have, at different places, and diagnose them.

    python benchmarks/beyond_catalogue.py --out /tmp/beyond --kinds drag,seal,valve,loadcell --seeds 1,2 [--effects all]

Each kind is a test effect written here (never added to the catalogue), acting at one place of the model,
its size drawn with the seed:

* ``drag``     - the body's force balance: a drag ``-c v|v|`` on the falling body (rig or aerodynamic drag),
  ``c`` in [3, 8] kg/m;
* ``seal``     - the seal's friction: a pressure-energised seal, ``mu A_s (P1 - Patm) tanh(v / 5 mm/s)``,
  ``mu A_s`` in [4, 10] e-6 m^2 (friction growing with chamber-1 pressure);
* ``valve``    - the damper's force: a check valve, a damping ``c v`` in compression only (``v > 0``),
  ``c`` in [150, 400] N s/m;
* ``pin``      - a metering pin written as a damper force, a damping ``c s v`` growing with the stroke,
  ``c`` in [1, 3] e4 N s/m^2: with the flow ``Q ~ A v`` it is nearly an orifice loss ``c' s Q`` too, so
  either place is its own (a real metering pin acts at the orifice);
* ``loadcell`` - the transducers: the load cell reads the strut's force plus the inertia of a mass
  ``m`` in [8, 20] kg between it and the strut, ``F + m a_body``;
* ``laminar``  - the orifice's law: a laminar passage in series, an extra loss ``R Q``, ``R`` in [2, 5] e8 Pa s/m^3;
* ``bladder``  - the chambers' law: a gas-charged bladder accumulator on chamber 1, precharged to 2 MPa, its gas
  compressing isothermally above the precharge, an extra compliance ``V_g p_pre / p^2`` for ``p > p_pre``
  (the entrapped air of the paper's eq (10) is free gas from the atmosphere up), ``V_g`` in [0.5, 1.5] cm^3;
* ``soil``     - the footpad's contact: a lossy soil layer, a damping ``c d' H(d)`` while in contact that does not
  grow with the penetration (the library's nearest term is Hunt-Crossley's ``d d'``), ``c`` in [1, 3] e4 N s/m.

Null kinds (``null-white``, ``null-coloured``, ``null-smoothing``: ``benchmarks/null_campaigns.py``'s campaigns)
must give nothing significant.

By default (``--stage``) each campaign's baseline is identified as the diagnosis identifies it
(``lsdjax.diagnose._run.baseline_sets``: the stages of ``lsdjax.fit``) and the stage beyond the catalogue runs on
it (``lsdjax.diagnose._beyond.discover``), without the catalogue's search; ``--full`` runs ``lsdjax.diagnose``
instead (``--effects``: its candidates; ``--learn always``).  A row is printed per campaign: the kind, the seed,
the true place, the place found first, the form with its reading, held-out gains, chi2/N before/after, whether
it is significant, the stage's time.  Results append to ``OUT/results.jsonl``; a finished (kind, seed) is
skipped when run again.  Synthetic data only.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import tomllib
from pathlib import Path
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from lsdjax.physics._effect import Effect, parameter

TRUE_PLACE = {"drag": "body_balance", "seal": "seal_friction", "valve": "damper_force", "pin": "damper_force|orifice_law",
              "loadcell": "transducers", "laminar": "orifice_law", "soil": "ground_contact", "bladder": "chamber_law"}
RANGES = {"drag": (3.0, 8.0), "seal": (4.0e-6, 1.0e-5), "valve": (150.0, 400.0), "pin": (1.0e4, 3.0e4), "loadcell": (8.0, 20.0),
          "laminar": (2.0e8, 5.0e8), "soil": (1.0e4, 3.0e4), "bladder": (0.5e-6, 1.5e-6)}


class RigDrag(Effect):
    """Test effect (not in the catalogue): quadratic drag on the body, ``-c v|v|`` on ``body_force_N``."""

    drag_kg_m: jnp.ndarray = parameter(0.0)
    name: ClassVar[str] = "rig_drag"
    equations: ClassVar[str] = "test effect"
    ports: ClassVar[tuple[str, ...]] = ("body_force_N",)

    def __call__(self, ctx, state, params):
        v = ctx["body_v_m_s"]
        return {"body_force_N": -self.drag_kg_m * v * jnp.abs(v)}, state


class PressureSeal(Effect):
    """Test effect: a pressure-energised seal, ``mu A_s (P1 - Patm) tanh(v / v0)`` on the damper's force."""

    area_m2: jnp.ndarray = parameter(0.0)
    name: ClassVar[str] = "pressure_seal"
    equations: ClassVar[str] = "test effect"
    ports: ClassVar[tuple[str, ...]] = ("damper_force_N", "friction_force_N")

    def __call__(self, ctx, state, params):
        gauge = ctx["p1_Pa"] - params.constants.atmospheric_pressure_Pa
        f = self.area_m2 * gauge * jnp.tanh(ctx["velocity_m_s"] / 5.0e-3)
        return {"damper_force_N": f, "friction_force_N": f}, state


class MeteringPin(Effect):
    """Test effect: damping growing with the stroke, ``c s v`` on the damper's force."""

    coefficient_N_s_m2: jnp.ndarray = parameter(0.0)
    name: ClassVar[str] = "metering_pin"
    equations: ClassVar[str] = "test effect"
    ports: ClassVar[tuple[str, ...]] = ("damper_force_N",)

    def __call__(self, ctx, state, params):
        return {"damper_force_N": self.coefficient_N_s_m2 * ctx["stroke_m"] * ctx["velocity_m_s"]}, state


class CheckValve(Effect):
    """Test effect: damping in compression only, ``c v H(v)`` on the damper's force (a smooth step of 2 mm/s)."""

    coefficient_N_s_m: jnp.ndarray = parameter(0.0)
    name: ClassVar[str] = "check_valve"
    equations: ClassVar[str] = "test effect"
    ports: ClassVar[tuple[str, ...]] = ("damper_force_N",)

    def __call__(self, ctx, state, params):
        v = ctx["velocity_m_s"]
        return {"damper_force_N": self.coefficient_N_s_m * v * jax.nn.sigmoid(v / 2.0e-3)}, state


class LaminarPassage(Effect):
    """Test effect: a laminar passage in series with the orifice, an extra loss ``R Q`` (an input-port modifier)."""

    resistance_Pa_s_m3: jnp.ndarray = parameter(0.0)
    name: ClassVar[str] = "laminar_passage"
    equations: ClassVar[str] = "test effect"
    ports: ClassVar[tuple[str, ...]] = ()

    def modify(self, ctx, state, params):
        return {"orifice_linear_resistance_Pa_s_m3": self.resistance_Pa_s_m3 * jnp.ones_like(ctx["flow_m3_s"])}


class LossySoil(Effect):
    """Test effect: a lossy soil layer, a damping ``c d' H(d)`` on the ground's normal force while in contact
    (``H`` a smooth step 10 um wide), the same at every penetration."""

    damping_N_s_m: jnp.ndarray = parameter(0.0)
    name: ClassVar[str] = "lossy_soil"
    equations: ClassVar[str] = "test effect"
    ports: ClassVar[tuple[str, ...]] = ("ground_normal_N",)

    def __call__(self, ctx, state, params):
        d = ctx["penetration_m"]
        return {"ground_normal_N": self.damping_N_s_m * ctx["penetration_rate_m_s"] * jax.nn.sigmoid(d / 1.0e-5)}, state


class BladderAccumulator(Effect):
    """Test effect: a bladder accumulator on chamber 1, precharged to ``p_pre = 2 MPa``; above it the gas volume
    ``V_g p_pre / p`` (isothermal) adds a compliance ``V_g p_pre / p^2``, switched on smoothly over 0.1 MPa."""

    gas_volume_m3: jnp.ndarray = parameter(0.0)
    name: ClassVar[str] = "bladder_accumulator"
    equations: ClassVar[str] = "test effect"
    ports: ClassVar[tuple[str, ...]] = ()
    precharge_Pa: ClassVar[float] = 2.0e6

    def modify(self, ctx, state, params):
        p = jnp.maximum(ctx["p1_Pa"], 1.0e5)
        on = jax.nn.sigmoid((p - self.precharge_Pa) / 1.0e5)
        return {"chamber_compliance1_m3_Pa": self.gas_volume_m3 * self.precharge_Pa / p ** 2 * on}


def make(kind: str, seed: int, out: Path) -> dict:
    """Write the campaign of ``kind`` and ``seed`` into ``out``; returns the truth of the test effect."""
    if kind.startswith("null-"):
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import null_campaigns

        null_campaigns.make(kind.removeprefix("null-"), seed, out)
        return {"kind": kind, "value": 0.0, "place": None}
    from lsdjax.synth import DEFAULT_NOISE, add_noise, make_campaign, simulate_campaign, truth_document
    from lsdjax.params import load_parameter_set
    from lsdjax.data import write_dataset
    from lsdjax.synth import default_config_path

    rng = np.random.default_rng(1000 + seed)
    value = float(rng.uniform(*RANGES[kind]))
    desc = f"Test effect outside the catalogue: {kind} = {value:.4g} (benchmarks/beyond_catalogue.py)."
    if kind == "loadcell":
        pset = load_parameter_set(default_config_path())
        legs = sorted(pset.dampers)
        tests, _ = simulate_campaign(pset, legs)
        import dataclasses
        tests = [dataclasses.replace(t, main_force_N={k: v + value * t.accel_m_s2 for k, v in t.main_force_N.items()})
                 if t.kind == "drop" else t for t in tests]
        noise = dict(DEFAULT_NOISE)
        noisy = add_noise(tests, noise, seed)
        truth = truth_document(pset, legs, noise, seed, (1, 2), [], default_config_path().name)
        truth["test_effect"] = {"kind": kind, "value": value}
        write_dataset(out, "beyond-catalogue-loadcell", "SYNTHETIC test campaign made by benchmarks/beyond_catalogue.py: "
                      f"the paper's model, its main force read by a load cell with {value:.3g} kg of inertia. Not a measurement.",
                      noisy, synthetic=True, overwrite=True, truth=truth)
    else:
        effect = {"drag": lambda: RigDrag(value), "seal": lambda: PressureSeal(value), "pin": lambda: MeteringPin(value),
                  "valve": lambda: CheckValve(value), "laminar": lambda: LaminarPassage(value),
                  "soil": lambda: LossySoil(value), "bladder": lambda: BladderAccumulator(value)}[kind]()
        where = "landing_effects" if kind in ("drag", "soil") else "damper_effects"
        make_campaign(out, seed=seed, overwrite=True, description=desc, **{where: (effect,)})
    return {"kind": kind, "value": value, "place": TRUE_PLACE[kind]}


def _stage_only(camp: Path) -> tuple[dict, float]:
    """The baseline identified as the diagnosis does, then the stage beyond the catalogue on it."""
    from lsdjax.data import load_dataset
    from lsdjax.diagnose import _beyond as B, _problem as P
    from lsdjax.diagnose._run import baseline_sets
    from lsdjax.diagnose._select import MemberFit
    from lsdjax.params import DamperParams, default_config_path, load_parameter_set

    ds = load_dataset(camp)
    legs = sorted({d for t in ds.drops() for d in t.stroke_m})
    base = load_parameter_set(default_config_path()).parameters("mean")
    sets, _ = baseline_sets(ds, legs, base, with_errors=True)
    records = P.drop_records(ds, legs)
    params = {d: base.replace(damper=DamperParams(**sets[d])) for d in legs}
    layout = P.Layout.of([])
    fit = MemberFit.paper(layout)
    t = time.perf_counter()
    d = B.discover(layout, fit, records, params)
    return d.to_dict(), time.perf_counter() - t


def run(kind: str, seed: int, root: Path, effects: str, full: bool) -> dict:
    camp = root / f"{kind}-s{seed}" / "campaign"
    camp.parent.mkdir(parents=True, exist_ok=True)
    truth = make(kind, seed, camp)
    out = camp.parent / "diagnosis"
    t = time.perf_counter()
    finding = "-"
    if full:
        from lsdjax.diagnose.__main__ import main as diagnose

        diagnose(["--data", str(camp), "--out", str(out), "--effects", effects, "--learn", "always"])
        doc = tomllib.loads((out / "diagnosis.toml").read_text())
        u, stage_s, finding = doc.get("unexplained", {}), doc["timings_s"].get("beyond the catalogue"), doc["finding"]
    else:
        u, stage_s = _stage_only(camp)
    wall = time.perf_counter() - t
    places = u.get("places", [])
    return {"kind": kind, "seed": seed, "true_place": truth["place"], "value": truth["value"], "finding": finding,
            "place": u.get("place"), "significant": u.get("significant"), "terms": u.get("terms"), "coefficients": u.get("coefficients"),
            "readings": u.get("readings"), "heldout": u.get("heldout"), "before": u.get("chi2_per_sample_before"),
            "after": u.get("chi2_per_sample_after"), "stage_s": stage_s, "wall_s": wall,
            "ranked": [p["place"] for p in places], "text": u.get("text"),
            "places": [{k: p[k] for k in ("place", "terms", "delta_bic", "heldout", "significant")} for p in places],
            "rivals": u.get("rivals", [])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="out/beyond")
    ap.add_argument("--kinds", default="drag,seal,valve,loadcell")
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--effects", default="all")
    ap.add_argument("--full", action="store_true", help="run lsdjax.diagnose (the catalogue's search too), not the stage alone")
    args = ap.parse_args(argv)
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    from lsdjax._cli import enable_compilation_cache

    enable_compilation_cache()  # the campaigns after the first load their compiled programs
    root = Path(args.out)
    root.mkdir(parents=True, exist_ok=True)
    done_path = root / "results.jsonl"
    rows = [json.loads(x) for x in done_path.read_text().splitlines()] if done_path.exists() else []
    done = {(r["kind"], r["seed"]) for r in rows}
    for kind in args.kinds.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            if (kind, seed) in done:
                continue
            row = run(kind, seed, root, args.effects, args.full)
            rows.append(row)
            with done_path.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(json.dumps(row), flush=True)
    print("\n| effect | seed | true place | place found | catalogue finding | form | reading | held-out gains | chi2/N before -> after "
          "| significant | stage s |\n|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        form = " + ".join(f"{c:.3g} {t}" for t, c in zip(r["terms"] or [], r["coefficients"] or [])) or "-"
        gains = ", ".join(f"{k} {100 * g:.0f} %" for k, g in (r["heldout"] or {}).items()) or "-"
        print(f"| {r['kind']} ({r['value']:.3g}) | {r['seed']} | {r['true_place']} | {r['place']} | {r['finding']} | {form} | "
              f"{'; '.join(r['readings'] or [])} | {gains} | {r['before'] or float('nan'):.3f} -> {r['after'] or float('nan'):.3f} | "
              f"{r['significant']} | {r['stage_s'] or float('nan'):.0f} |")
    real = [r for r in rows if r["true_place"] is not None]
    right = [r for r in real if r["place"] in r["true_place"].split("|") and r["significant"]]
    false = [r for r in rows if r["significant"] and r["place"] not in (r["true_place"] or "").split("|")]
    print(f"\n{len(right)} of {len(real)} concealed effects found at their place and significant; "
          f"{len(false)} false findings (a significant form at another place, or on a null campaign)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
