"""Synthetic test campaigns: simulate every test of a campaign, add sensor noise, write it.

``python -m lsdjax.synth --out DIR [--config ...] [--noise ...] [--seed N]`` writes, in the
exchange format of ``shared/DATA_FORMAT.md``:

* the quasi-static test of each damper (the last of two 0 -> 38 mm -> 0 cycles at
  0.2 mm/s, 30 Hz), with that damper's parameters;
* drops from 0.04 m (condition 1) and 0.10 m (condition 2), 0-0.5 s at 5 kHz, all four
  legs, each leg with its own damper's parameters (the symmetric 3-DOF model run once per
  leg; the body acceleration is the mean of the four quarter-vehicle models);
* white Gaussian sensor noise (defaults: stroke 0.05 mm, forces 10 N, acceleration
  0.5 m/s^2, quasi-static force 5 N, all rms), seeded;
* ``truth.toml``: every parameter, effect, noise level and the seed that made it.

The manifest says ``synthetic = true`` and the description starts with "SYNTHETIC".
The same seed and inputs give the same bytes.

Concealed effects: ``--conceal NAME[,NAME...]`` adds effects of the candidate catalogue
(:mod:`lsdjax.catalogue`; ``python -m lsdjax.diagnose --list``) to the simulated physics,
each with an amplitude drawn at random (seeded, from the documented range of each of its
parameters) unless given as ``NAME:param=value;param=value``.  :func:`simulate_campaign` also
takes any extra :class:`lsdjax.physics.Effect` for the damper and the landing.  Everything
concealed is recorded in ``truth.toml`` (``[[effects]]`` with parameters) and nowhere else:
the manifest says only that the campaign may carry concealed effects.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from . import __version__
from .errors import LsdjaxError
from .params import ParameterSet, default_config_path, load_parameter_set, parameter_set_to_toml
from .physics import Effect

CONDITIONS = {1: 0.04, 2: 0.10}
DEFAULT_NOISE = {"stroke_m": 5.0e-5, "force_N": 10.0, "accel_m_s2": 0.5, "qs_force_N": 5.0}


def _check_seed(seed, flag: str = "seed") -> int:
    """``seed`` as an int >= 0 (what numpy's PCG64 takes), else :class:`LsdjaxError` naming ``flag``."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise LsdjaxError(f"{flag} {seed!r}: expected an integer >= 0")
    return int(seed)


def parse_noise(text: str) -> dict[str, float]:
    """``default``, ``none``, or ``key=value`` pairs (keys of :data:`DEFAULT_NOISE`), comma separated."""
    if text in ("", "default"):
        return dict(DEFAULT_NOISE)
    if text == "none":
        return {k: 0.0 for k in DEFAULT_NOISE}
    out = dict(DEFAULT_NOISE)
    for item in text.split(","):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in DEFAULT_NOISE:
            raise LsdjaxError(f"--noise {text!r}: expected default, none or key=value with keys {sorted(DEFAULT_NOISE)}")
        try:
            v = float(value)
        except ValueError:
            raise LsdjaxError(f"--noise {text!r}: {key} = {value!r} is not a number") from None
        if not (np.isfinite(v) and v >= 0):
            raise LsdjaxError(f"--noise {text!r}: {key} must be a finite rms >= 0")
        out[key] = v
    return out


def _effect_record(effect) -> dict:
    """Name, equations and scalar parameters of an effect, for truth.toml."""
    if isinstance(effect, tuple):  # (catalogue name, values) of a concealed candidate
        from .catalogue import get

        name, values = effect
        cand = get(name)
        return {"name": name, "equations": cand.module.equations, "catalogue": True, "parameters": dict(values)}
    params = {}
    for f in dataclasses.fields(effect):
        v = getattr(effect, f.name)
        if isinstance(v, (int, float)) or (hasattr(v, "shape") and np.ndim(v) == 0):
            params[f.name] = float(v)
    return {"name": effect.name, "equations": effect.equations, "parameters": params}


def parse_conceal(text: str, seed: int) -> dict[str, dict[str, float]]:
    """``NAME[:p=v;p=v][,NAME...]`` -> catalogue name -> parameter values (missing ones drawn, seeded)."""
    from .catalogue import get

    out = {}
    rng = np.random.Generator(np.random.PCG64([int(seed), 7]))  # a stream apart from the noise's
    for item in [t.strip() for t in text.split(",") if t.strip()]:
        name, _, rest = item.partition(":")
        try:
            cand = get(name.strip())
        except LsdjaxError as err:
            raise LsdjaxError(f"--conceal {item!r}: {err}") from None
        vals = cand.draw(rng)
        for kv in [x for x in rest.split(";") if x.strip()]:
            k, sep, v = kv.partition("=")
            k = k.strip()
            if not sep or k not in cand.module.parameters:
                raise LsdjaxError(f"--conceal {item!r}: expected param=value with params {sorted(cand.module.parameters)}")
            try:
                vals[k] = float(v)
            except ValueError:
                raise LsdjaxError(f"--conceal {item!r}: {k} = {v!r} is not a number") from None
            lo, hi = cand.bounds(k)
            if not lo <= vals[k] <= hi:
                raise LsdjaxError(f"--conceal {item!r}: {k} = {vals[k]:g} outside the catalogue's range [{lo:g}, {hi:g}]")
        out[cand.name] = vals
    return out


def simulate_campaign(pset: ParameterSet, legs: Sequence, *, conditions: Sequence[int] = (1, 2), quasi_static: bool = True,
                      damper_effects: Sequence[Effect] = (), landing_effects: Sequence[Effect] = (),
                      conceal: Optional[dict] = None):
    """Noise-free records of a campaign.

    ``legs`` lists, per leg, the damper table to use (``"mean"`` or a number); leg ``k``
    is recorded as damper ``k`` (1-based) when ``legs == ["mean"]*4``, else as the damper
    number itself. Returns ``(tests, raw)`` where ``raw`` maps test id to the full
    simulator outputs of the first leg (for plots and headline numbers).
    """
    import jax.numpy as jnp

    from .data import DropTest, QuasiStaticTest
    from .simulation import Simulation
    from .solver import SolverConfig
    from .systems import DamperModel, Landing

    from .catalogue import build_variant

    variant = build_variant(conceal or {}, base_damper=DamperModel(effects=DamperModel().effects + tuple(damper_effects)),
                            base_landing_effects=Landing().effects + tuple(landing_effects))
    damper, landing = variant.landing.damper, variant.landing
    numbers = list(range(1, len(legs) + 1)) if all(l == "mean" for l in legs) else [int(l) for l in legs]
    # the campaign's truth is integrated with the explicit reference solver (rtol 1e-6), whatever
    # solver a fit of it uses, so a fit never mistakes its own integration error for data
    sims = {n: Simulation(pset.parameters(which), damper=damper, landing=landing, solver=SolverConfig(), name=f"damper {which}")
            for n, which in zip(numbers, legs)}
    offsets = ({n: float(variant.asymmetry.height_offsets_m(n)) for n in numbers} if variant.asymmetry is not None
               else {n: 0.0 for n in numbers})

    def observed(run):
        if variant.sensors is None:
            return run
        seen = variant.sensors.observe(jnp.asarray(run["time_s"]), {k: jnp.asarray(v) for k, v in run.items()})
        return {k: np.asarray(v) for k, v in seen.items()}

    tests, raw = [], {}
    for cond in conditions:
        h = CONDITIONS[cond]
        runs = {n: observed(sims[n].drop(h + offsets[n])) for n in numbers}
        first = runs[numbers[0]]
        tid = f"drop-c{cond}"
        raw[tid] = first
        tests.append(DropTest.new(
            tid, cond, h, first["time_s"], {n: r["stroke_m"] for n, r in runs.items()}, sample_rate_hz=5000.0,
            main_force_N={n: r["main_force_N"] for n, r in runs.items()},
            aux_force_N={n: r["aux_force_N"] for n, r in runs.items()},
            accel_m_s2=np.mean([r["accel_m_s2"] for r in runs.values()], axis=0),
            file=f"drop_c{cond}.csv",
        ))
    if quasi_static:
        for n in numbers:
            q = sims[n].quasi_static()
            tid = f"qs-d{n}"
            raw[tid] = q
            tests.append(QuasiStaticTest.new(tid, n, q["time_s"], q["stroke_m"], -q["damper_force_N"], speed_m_s=2.0e-4,
                                             sample_rate_hz=30.0, file=f"qs_d{n}.csv"))
    return tests, raw


def add_noise(tests, noise: dict[str, float], seed: int):
    """Copies of ``tests`` with white Gaussian noise of the given rms per channel (seeded, deterministic).

    Drop strokes get ``stroke_m``, main and aux forces ``force_N``, acceleration
    ``accel_m_s2``; quasi-static forces ``qs_force_N`` (the machine's stroke is exact).
    Noise never pushes a stroke below the format's -1 mm limit (it is 0.05 mm rms).
    """
    from .data import DropTest, QuasiStaticTest

    rng = np.random.Generator(np.random.PCG64(seed))

    def noisy(x, rms):
        x = np.asarray(x, dtype=np.float64)
        return x + rms * rng.standard_normal(x.shape) if rms > 0 else x.copy()

    out = []
    for t in tests:
        if isinstance(t, QuasiStaticTest):
            out.append(dataclasses.replace(t, force_N=noisy(t.force_N, noise["qs_force_N"])))
        elif isinstance(t, DropTest):
            out.append(dataclasses.replace(
                t,
                stroke_m={k: noisy(v, noise["stroke_m"]) for k, v in t.stroke_m.items()},
                main_force_N={k: noisy(v, noise["force_N"]) for k, v in t.main_force_N.items()},
                aux_force_N={k: noisy(v, noise["force_N"]) for k, v in t.aux_force_N.items()},
                accel_m_s2=None if t.accel_m_s2 is None else noisy(t.accel_m_s2, noise["accel_m_s2"]),
            ))
        else:  # pragma: no cover - no other record kinds exist
            raise TypeError(type(t))
    return out


def truth_document(pset: ParameterSet, legs, noise, seed, conditions, effects: Sequence[Effect], config: str) -> dict:
    """What ``truth.toml`` holds: the parameter set (lsd-params/1 layout), noise, seed, effects."""
    doc = parameter_set_to_toml(pset)
    doc.pop("format")
    return {
        "format": "lsd-truth/1",
        "generator": f"lsdjax.synth {__version__}",
        "config": config,
        "seed": int(seed),
        "legs": [str(l) for l in legs],
        "conditions": {str(c): {"drop_height_m": CONDITIONS[c]} for c in conditions},
        "noise_rms": dict(noise),
        "effects": [_effect_record(e) for e in effects],
        "parameters": doc,
    }


def make_campaign(out_dir, *, config=None, noise=None, seed: int = 0, damper_effects=(), landing_effects=(),
                  conceal: Optional[dict] = None, name: str = "lsdjax-synthetic-campaign", overwrite: bool = False,
                  description: str = ""):
    """Simulate, add noise and write a full synthetic campaign; return its path.

    ``out_dir`` is checked before anything is simulated (:func:`lsdjax.data.check_target`:
    an existing folder needs ``overwrite`` and is replaced only if it holds a synthetic dataset
    and nothing else; its parent must exist), and so are the parameter file and ``seed``.
    """
    from .data import write_dataset
    from .data import check_target

    cfg = Path(config) if config else default_config_path()
    pset = load_parameter_set(cfg)
    _check_seed(seed)
    check_target(out_dir, overwrite=overwrite)
    legs = sorted(pset.dampers) or ["mean"] * 4
    noise = dict(DEFAULT_NOISE) if noise is None else noise
    tests, _ = simulate_campaign(pset, legs, damper_effects=damper_effects, landing_effects=landing_effects, conceal=conceal)
    noisy = add_noise(tests, noise, seed)
    effects = list(damper_effects) + list(landing_effects) + list((conceal or {}).items())
    if effects:
        description = ("It may carry physical effects beyond the paper's model; what it carries is recorded in truth.toml "
                       "only. " + description)
    desc = ("SYNTHETIC test campaign made by lsdjax.synth: quasi-static tests of dampers "
            f"{', '.join(map(str, legs))} and drops from 0.04 m and 0.10 m with each leg's own damper, "
            f"sensor noise {noise}, seed {seed}. Not a measurement. " + description).strip()
    cfg_label = cfg.name if cfg == default_config_path() else str(cfg)
    return write_dataset(out_dir, name, desc, noisy, synthetic=True, overwrite=overwrite,
                         truth=truth_document(pset, legs, noise, seed, (1, 2), effects, cfg_label),
                         extra_manifest={"generator": f"lsdjax.synth {__version__}"})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lsdjax.synth", description="Write a synthetic test campaign in the exchange format.")
    ap.add_argument("--out", required=True, help="output dataset folder")
    ap.add_argument("--config", default=None, help="parameter file (lsd-params/1), default configs/paper.toml")
    ap.add_argument("--noise", default="default", help="default | none | e.g. stroke_m=5e-5,force_N=10,accel_m_s2=0.5,qs_force_N=5")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--conceal", default="", help="catalogue effects to conceal: NAME[:param=value;...][,NAME...] "
                    "(amplitudes not given are drawn from the catalogue's ranges with --seed)")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace an earlier synthetic dataset in --out (never measured data, never other files)")
    args = ap.parse_args(argv)
    from ._cli import run_cli

    message = lambda text: print(text, file=sys.stderr)  # noqa: E731
    return run_cli(lambda: _run(args), "lsdjax.synth", message, interrupted="interrupted: nothing was written")


def _run(args) -> int:
    from ._cli import check_dataset_out, load_parameter_set_arg

    # every option first, then --out, and only then the simulation (which takes seconds)
    seed = _check_seed(args.seed, "--seed")
    noise = parse_noise(args.noise)
    conceal = parse_conceal(args.conceal, seed) if args.conceal else None
    if args.config:
        load_parameter_set_arg(Path(args.config), "--config")
    out = check_dataset_out(args.out, args.overwrite, "--out")
    path = make_campaign(out, config=args.config, noise=noise, seed=seed, overwrite=args.overwrite, conceal=conceal)
    print(f"wrote SYNTHETIC campaign {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
