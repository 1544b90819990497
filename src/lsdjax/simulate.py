"""``python -m lsdjax.simulate``: noise-free predictions written as a dataset in the exchange format.

Drop condition 1 is a 0.04 m drop, condition 2 a 0.10 m drop (0-0.5 s at
5000 Hz); ``--quasi-static`` adds the quasi-static test of each damper (last
of two 0 -> 38 mm -> 0 cycles at 0.2 mm/s, 30 Hz).  Each leg of the symmetric
3-DOF model is simulated with its own damper's parameters (``--damper all``) or
with one set for all four legs (``--damper mean`` or a damper number); the body
acceleration channel is then the mean of the legs' quarter-vehicle models.
The output is labelled SYNTHETIC in its manifest.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Optional

import numpy as np

from . import __version__
from .errors import LsdjaxError
from .params import default_config_path
from .simulation import headline_numbers
from .synth import CONDITIONS, simulate_campaign

PAPER = {  # the paper's numbers, for side-by-side printing (section 5; Fig 9 measured values)
    1: {"touchdown_time_s": 0.0903, "main_force_touchdown_valley_N": -2059.4, "main_force_at_0.097s_N": -1035.7,
        "main_force_peak_N": -3263.2, "main_force_peak_time_s": 0.216, "aux_force_peak_N": 1403.5,
        "max_stroke_time_s": 0.215, "rebound_m": 8.79e-3},
    2: {"touchdown_time_s": 0.1428, "main_force_peak_N": -3941.1, "aux_force_peak_N": 1681.7,
        "max_stroke_time_s": 0.268, "rebound_m": 14.37e-3},
}


OVERVIEW = "overview.png"  # the figure written into the dataset folder with the records


def _parse_dampers(text: str, available: list[int]) -> list:
    if text == "mean":
        return ["mean"]
    if text == "all":
        return list(available)
    try:
        out = [int(x) for x in text.split(",")]
    except ValueError:
        raise LsdjaxError(f"--damper {text!r}: expected mean, all or damper numbers like 1,3") from None
    if len(set(out)) != len(out):
        raise LsdjaxError(f"--damper {text!r}: a damper is named twice")
    missing = [d for d in out if d not in available]
    if missing:
        raise LsdjaxError(f"--damper {text!r}: the parameter file has no damper {missing} (it has {available})")
    return out


def build_campaign(pset, dampers: list, conditions: list[int], quasi_static: bool, effects: Optional[dict] = None):
    """Simulate; return (tests, drops-by-condition of the first leg, its quasi-static run, headline numbers).

    ``effects``: catalogue effects ``{name: {parameter: value}}`` added to the paper's model
    (default: those the parameter file carries, :func:`lsdjax.catalogue.effects_of`), with any term found
    beyond the catalogue it carries (:func:`lsdjax.catalogue.discovered_of`)."""
    from .catalogue import discovered_of, effects_of

    legs = ["mean"] * 4 if dampers == ["mean"] else list(dampers)
    effects = effects_of(pset) if effects is None else effects
    tests, raw = simulate_campaign(pset, legs, conditions=conditions, quasi_static=quasi_static, conceal=effects,
                                   discovered=discovered_of(pset))
    drops = {c: raw[f"drop-c{c}"] for c in conditions}
    heads: dict = {c: headline_numbers(d) for c, d in drops.items()}
    qs_first = next((raw[t.id] for t in tests if t.kind == "quasi_static"), None)
    if qs_first is not None:
        heads["qs_force_at_38mm_N"] = float(-qs_first["damper_force_N"][int(np.argmax(qs_first["stroke_m"]))])
    return tests, drops, qs_first, heads


def format_headlines(heads: dict) -> str:
    lines = []
    for cond in sorted(k for k in heads if isinstance(k, int)):
        h, ref = heads[cond], PAPER.get(cond, {})
        lines.append(f"condition {cond} (drop {CONDITIONS[cond]} m):")
        for key, val in h.items():
            paper = ref.get(key)
            extra = f"   (paper {paper:g})" if paper is not None else ""
            lines.append(f"  {key:36s} {val if isinstance(val, (bool, int)) else f'{val:.6g}'}{extra}")
    if "qs_force_at_38mm_N" in heads:
        lines.append(f"quasi-static force at 38 mm (tension +): {heads['qs_force_at_38mm_N']:.1f} N")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lsdjax.simulate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output dataset folder (must not exist, or use --overwrite)")
    ap.add_argument("--config", default=None, help="parameter file (lsd-params/1), default configs/paper.toml")
    ap.add_argument("--damper", default="mean", help="mean | all | damper numbers, e.g. 1,3")
    ap.add_argument("--conditions", default="1,2", help="drop conditions: 1 = 0.04 m, 2 = 0.10 m")
    ap.add_argument("--quasi-static", action="store_true", help="also simulate each damper's quasi-static test")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace an earlier simulated dataset in --out (never measured data, never other files)")
    args = ap.parse_args(argv)
    from ._cli import run_cli

    message = lambda text: print(text, file=sys.stderr)  # noqa: E731
    return run_cli(lambda: _run(args), "lsdjax.simulate", message, interrupted="interrupted: nothing was written")


def _parse_conditions(text: str) -> list[int]:
    try:
        conditions = [int(c) for c in text.split(",") if c.strip()]
    except ValueError:
        raise LsdjaxError(f"--conditions {text!r}: expected a list like 1,2") from None
    bad = [c for c in conditions if c not in CONDITIONS]
    if bad or not conditions:
        raise LsdjaxError(f"--conditions {text!r}: known conditions are 1 (0.04 m) and 2 (0.10 m)")
    if len(set(conditions)) != len(conditions):
        raise LsdjaxError(f"--conditions {text!r}: a condition is named twice")
    return conditions


def _run(args) -> int:
    import tempfile

    from ._cli import check_dataset_out, enable_compilation_cache, load_parameter_set_arg
    from .catalogue import discovered_of, effects_of
    from .data import write_dataset

    # every option first, then --out, and only then the simulation (which takes seconds)
    cfg = Path(args.config) if args.config else default_config_path()
    pset = load_parameter_set_arg(cfg, "--config")
    dampers = _parse_dampers(args.damper, sorted(pset.dampers))
    conditions = _parse_conditions(args.conditions)
    effects = effects_of(pset)
    out = check_dataset_out(args.out, args.overwrite, "--out", keep=(OVERVIEW,))
    enable_compilation_cache()  # a second run with the same shapes loads its compiled solves instead of recompiling

    tests, drops, qs, heads = build_campaign(pset, dampers, conditions, args.quasi_static, effects)
    label = "mean damper on every leg" if dampers == ["mean"] else f"dampers {dampers}"
    if effects:
        label += "; with " + ", ".join(f"{n} ({', '.join(f'{k} = {v:.4g}' for k, v in vals.items())})" for n, vals in effects.items())
        print(f"the parameter file carries catalogue effects, simulated with the paper's model: {label.split('; with ')[1]}")
    for term in discovered_of(pset):
        print(f"the parameter file carries a term found beyond the catalogue at {term.place}, simulated with the model: "
              + " + ".join(f"{float(c):.4g} * {t}" for t, c in zip(term.terms, term.coefficients)))
    from .plots import drop_overview

    with tempfile.TemporaryDirectory() as tmp:  # the figure is written with the dataset, in one step
        png = drop_overview(drops, qs, Path(tmp) / OVERVIEW).read_bytes()
    out = write_dataset(
        out, "lsdjax-simulate", f"SYNTHETIC noise-free predictions of lsdjax {__version__} ({label}), config {cfg}",
        tests, synthetic=True, overwrite=args.overwrite, extra_manifest={"generator": f"lsdjax.simulate {__version__}"},
        attachments={OVERVIEW: png},
    )
    print(format_headlines(heads))
    print(f"wrote {out} ({len(tests)} tests) and {Path(out) / OVERVIEW}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
