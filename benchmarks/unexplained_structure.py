"""Beyond the catalogue: conceal an effect the catalogue does NOT have, and let the diagnosis state its form.

    python benchmarks/unexplained_structure.py [--out out/unexplained] [--effects ...] [--drag 6]

The concealed effect is a quadratic drag on the falling body, ``F = -c v_c |v_c|`` (a test
effect defined here, not a claim about any rig; ``c`` in kg/m).  It shows in the free-fall
acceleration, which no catalogue candidate changes.  Expected: no catalogue candidate is
significant (or a weak one), and the learned residual term on the body's force balance,
regressed on its library, comes out dominated by ``body_v_m_s*|body_v_m_s|`` with a
coefficient near ``-c``.
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path
from typing import ClassVar

import jax.numpy as jnp

from lsdjax.physics._effect import Effect, parameter


class RigDrag(Effect):
    """Test effect (not in the catalogue): quadratic drag on the body, ``-c v|v|`` on ``body_force_N``."""

    drag_kg_m: jnp.ndarray = parameter(0.0)
    name: ClassVar[str] = "rig_drag"
    equations: ClassVar[str] = "test effect"
    ports: ClassVar[tuple[str, ...]] = ("body_force_N",)

    def __call__(self, ctx, state, params):
        v = ctx["body_v_m_s"]
        return {"body_force_N": -self.drag_kg_m * v * jnp.abs(v)}, state


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="out/unexplained")
    ap.add_argument("--effects", default="all")
    ap.add_argument("--drag", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=21)
    args = ap.parse_args(argv)
    from lsdjax.diagnose.__main__ import main as diagnose
    from lsdjax.synth import make_campaign

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    camp = make_campaign(out / "campaign", seed=args.seed, landing_effects=(RigDrag(args.drag),), overwrite=True)
    t = time.perf_counter()
    rc = diagnose(["--data", str(camp), "--out", str(out / "diagnosis"), "--effects", args.effects])
    doc = tomllib.loads((out / "diagnosis" / "diagnosis.toml").read_text())
    print(f"finding: {doc['finding']}  ({time.perf_counter() - t:.0f} s, rc {rc})")
    if "unexplained" in doc:
        u = doc["unexplained"]
        print(f"unexplained structure significant: {u['significant']}")
        print(u["text"])
    return rc


if __name__ == "__main__":
    sys.exit(main())
