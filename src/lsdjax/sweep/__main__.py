"""``python -m lsdjax.sweep``: parse the options, call :func:`lsdjax.sweep.sweep` (spelling options as flags), save and print.

Writes ``OUT/summary.toml``, ``OUT/samples.npz`` and the figures (:meth:`lsdjax.sweep.Sweep.save`),
checkpointing every block to ``OUT/.batches``.  docs/sweep.md has the commands for several devices
and hosts.
"""

from __future__ import annotations

import argparse
import sys

from ..errors import LsdjaxError


def _parser() -> argparse.ArgumentParser:
    from . import BATCH, ENVELOPE_SAMPLES, MASS_KG, RTOL, VELOCITY_M_S

    ap = argparse.ArgumentParser(prog="python -m lsdjax.sweep", description="Dispersion sweep of landing loads.")
    ap.add_argument("--params", default=None, help="params.toml from lsdjax.fit")
    ap.add_argument("--config", default=None, help="any lsd-params/1 file (default configs/paper.toml)")
    ap.add_argument("--n", type=int, default=10000, help="number of samples (default 10000)")
    ap.add_argument("--velocity", default=None, help=f"touchdown velocity range lo:hi [m/s], uniform (default {VELOCITY_M_S[0]:g}:{VELOCITY_M_S[1]:g})")
    ap.add_argument("--height", default=None, help="drop height range lo:hi [m], uniform (in place of --velocity)")
    ap.add_argument("--mass", default=f"{MASS_KG[0]:g}:{MASS_KG[1]:g}", help="upper (quarter-vehicle) mass range lo:hi [kg]")
    ap.add_argument("--dispersion", default="covariance", choices=("covariance", "std_error"))
    ap.add_argument("--limit", action="append", default=[], help="name=value, e.g. force_N=6000 (repeatable)")
    ap.add_argument("--batch", type=int, default=BATCH, help="block width: samples per vmapped call on one device (evened out over the blocks)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--envelope", type=int, default=ENVELOPE_SAMPLES, help="time histories kept for the envelope figure (the first samples')")
    ap.add_argument("--out", default="out/sweep")
    ap.add_argument("--resume", action="store_true", help="reuse the finished blocks of an identical earlier sweep in --out")
    ap.add_argument("--fresh", action="store_true", help="discard the finished blocks of a sweep with other options in --out")
    ap.add_argument("--rtol", type=float, default=RTOL, help="solver relative tolerance on the scaled state (atol = rtol/100)")
    ap.add_argument("--distributed", action="store_true", help="call jax.distributed.initialize() first (cluster auto-detection)")
    ap.add_argument("--process-index", type=int, default=None, help="this process's share of the blocks (default jax.process_index())")
    ap.add_argument("--process-count", type=int, default=None, help="number of processes sharing --out (default jax.process_count())")
    ap.add_argument("--wait-s", type=float, default=86400.0, help="how long process 0 waits for the other processes' blocks")
    return ap


def main(argv=None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    args = _parser().parse_args(argv)
    from .._cli import run_cli

    return run_cli(lambda: _run(args), "lsdjax.sweep", lambda text: print(text, file=sys.stderr),
                   interrupted="\ninterrupted: rerun with --resume to keep the finished blocks")


def _range(text: str, flag: str):
    """``"lo:hi"`` as two floats (their order and sign are checked by :func:`lsdjax.sweep.sweep`)."""
    try:
        lo, hi = (float(x) for x in text.split(":"))
    except ValueError:
        raise LsdjaxError(f"{flag} {text!r}: expected lo:hi, two numbers") from None
    return lo, hi


def _limits(items) -> dict:
    """The ``--limit name=value`` items as ``{name: value}``."""
    limits = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            limits[key] = float(value)
        except ValueError:
            raise LsdjaxError(f"--limit {item!r}: {value!r} is not a number (expected name=value)") from None
    return limits


def _flag(args, err) -> str:
    """The flag and the text the user gave for the option an :class:`OptionError` names."""
    if err.option == "params":
        return f"--params {args.params}" if args.params else f"--config {args.config}"
    if err.option == "limits":
        return "--limit " + next((i for i in args.limit if i.partition("=")[0] == err.key), ",".join(args.limit))
    if err.option in ("resume", "fresh"):
        return f"--{err.option}"
    flag = {"out_dir": "out", "process_index": "process-index", "process_count": "process-count", "wait_s": "wait-s"}.get(err.option, err.option)
    text = getattr(args, flag.replace("-", "_"), None)
    return f"--{flag} {err.value if text is None else text}"


def _run(args) -> int:
    from .._cli import enable_compilation_cache
    from ..params import default_config_path
    import numpy as np

    from . import LIMIT_ALIASES, OUTPUTS, _sweep
    from ._options import CLI_SPELLING, OptionError

    kwargs = dict(velocity=None if args.velocity is None else _range(args.velocity, "--velocity"), mass=_range(args.mass, "--mass"),
                  height=None if args.height is None else _range(args.height, "--height"), dispersion=args.dispersion, limits=_limits(args.limit),
                  seed=args.seed, batch=args.batch, rtol=args.rtol, envelope=args.envelope, out_dir=args.out, resume=args.resume,
                  fresh=args.fresh, process_index=args.process_index, process_count=args.process_count, wait_s=args.wait_s)
    enable_compilation_cache()
    if args.distributed:
        import jax

        jax.distributed.initialize()
    try:
        result = _sweep(args.params or args.config or str(default_config_path()), args.n, **kwargs, progress=True, spelling=CLI_SPELLING)
    except OptionError as err:
        raise LsdjaxError(err.for_cli(_flag(args, err))) from None
    if result is None:
        import jax

        proc = jax.process_index() if args.process_index is None else args.process_index
        nproc = jax.process_count() if args.process_count is None else args.process_count
        print(f"process {proc} of {nproc}: its blocks are in {args.out}/.batches; process 0 writes the summary")
        return 0
    result.save(args.out)
    ok = result.samples["ok"]
    print(f"{int(ok.sum())}/{result.n} landings on {result.devices} device(s) in {result.wall_time_s:.1f} s; failed: {len(result.failed)}")
    for name in OUTPUTS:
        s = result.summary[name]
        print(f"  {name:20s} mean {s['mean']:10.4g}  std {s['std']:10.4g}  q01 {s['q01']:10.4g}  q50 {s['q50']:10.4g}  q99 {s['q99']:10.4g}")
    for key, lim in result.limits.items():
        name = LIMIT_ALIASES.get(key, key)
        count = int(np.sum(result.samples[name][ok] > lim))
        print(f"  P({key} > {lim:g}) = {result.summary[name]['exceedance'][lim]:.4f} ({count} samples)")
    top = sorted(result.sensitivities["peak_main_force_N"].items(), key=lambda kv: -abs(kv[1]))[:4]
    print("  peak main force sensitivity (dlog/dlog): " + ", ".join(f"{k} {v:+.3f}" for k, v in top))
    return 0


if __name__ == "__main__":
    sys.exit(main())
