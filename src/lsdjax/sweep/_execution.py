"""Running the samples: blocks, devices, hosts, block files and resume.

The samples are cut into blocks of one width (:func:`plan_blocks`); blocks go one per local
device, placed with ``jax.device_put``, and the same single-device compiled program runs on
every device concurrently (JAX dispatches asynchronously).  The plan never depends on the
hardware, so every sample is computed at the same position of the same program whatever the
number of devices or processes, and the results are identical to the last bit (tested with two
forced host devices and with two processes; docs/sweep.md says why no SPMD mesh is used).

Several processes (hosts) share one sweep through the block files in a common folder: process
``p`` of ``P`` computes every ``P``-th block, and process 0 waits for the others' files and
merges them.  :func:`open_batches` guards the folder: it keeps the block files of an identical
run, and refuses to discard another run's unless told to.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np

from ..errors import LsdjaxError
from ._options import OptionError
from ._program import OUTPUTS, RTOL, _batch_program, _Constant, envelope_times

ENVELOPE_SAMPLES = 2000  # time histories kept by default (the first samples): memory stays flat in n
META_LAYOUT = 2  # the layout of .batches/meta.json; a folder of another layout is another run's


def plan_blocks(velocity_m_s, batch: int):
    """Split the samples into blocks of equal width (one vmapped program call each).

    The samples are taken in order of touchdown velocity (which sets most of the step count:
    a vmapped batch runs until its slowest member ends, so similar members waste less), and
    the number of blocks is ``ceil(n / batch)`` with the width evened out to
    ``ceil(n / blocks)`` (so at most ``blocks - 1`` padded slots instead of up to ``batch - 1``).
    The plan depends on the samples and ``batch`` only, never on the devices or processes,
    so every sample is computed in the same program at the same position whatever the
    hardware: results are identical to the last bit.  Returns ``(width, [index arrays])``.
    """
    n = len(velocity_m_s)
    order = np.argsort(np.asarray(velocity_m_s), kind="stable")
    n_blocks = -(-n // batch)
    width = -(-n // n_blocks)
    return width, [order[k * width:(k + 1) * width] for k in range(n_blocks) if k * width < n]


def open_batches(out_dir: Path, options: dict, fingerprint: str, *, resume: bool, fresh: bool, process_count: int = 1,
                 message=None) -> Path:
    """Prepare ``out_dir/.batches`` for a run with these ``options`` (readable) and ``fingerprint``.

    Saved progress is never lost unsaid: ``meta.json`` keeps the fingerprint and whether that
    run finished (:func:`finish_batches`).

    * ``resume`` or several processes: block files of an identical run are kept and reused;
      those of a run with other options are an error naming the options that differ.
    * Otherwise the block files of a *finished* run are replaced (said through ``message``);
      those of an unfinished run are an error (pass ``resume`` to continue an identical one)
      unless ``fresh``, which discards them and says so.

    Writes ``meta.json`` (``done`` false) and returns the folder.  Messages and errors name
    other options as ``{token}``s (:func:`lsdjax.sweep._options.spell`).  Several processes
    may call it at once: with more than one nothing is ever removed.
    """
    say = message or (lambda text: None)
    bdir = Path(out_dir) / ".batches"
    blocks = sorted(bdir.glob("block_*.npz")) if bdir.is_dir() else []
    try:
        old = json.loads((bdir / "meta.json").read_text()) if (bdir / "meta.json").is_file() else None
    except (OSError, ValueError):
        old = {}  # unreadable: treated as another run's
    if old is not None and not isinstance(old, dict):
        old = {}
    same = old is not None and old.get("layout") == META_LAYOUT and old.get("fingerprint") == fingerprint
    done = old is not None and old.get("done") is True
    keep = resume or process_count > 1
    what = f"{bdir} holds {len(blocks)} finished block(s) of "
    if keep:
        if old is not None and not same:
            differ = _differences(old.get("options"), options)
            raise OptionError("out_dir", str(out_dir), what + f"a sweep with other options ({differ}); "
                              + ("give every process the same options, or use another {out_dir}" if process_count > 1
                                 else "rerun with those options, or pass {fresh} instead of {resume} to discard them"))
        if blocks:
            say(f"lsdjax.sweep: resuming: {len(blocks)} finished block(s) in {bdir}")
        elif resume and process_count == 1:
            say(f"lsdjax.sweep: {{resume}}: no finished blocks in {bdir}; starting from the beginning")
    elif blocks:
        if done:
            say(f"lsdjax.sweep: replacing the {len(blocks)} block(s) of the finished sweep in {bdir}")
        elif fresh:
            say(f"lsdjax.sweep: discarding {len(blocks)} finished block(s) of an unfinished sweep in {bdir} ({{fresh}})")
        elif same:
            raise OptionError("out_dir", str(out_dir), what + "an unfinished sweep with these options; pass {resume} to continue "
                              "it, or {fresh} to discard them")
        else:
            differ = _differences(old.get("options") if old else None, options)
            raise OptionError("out_dir", str(out_dir), what + f"an unfinished sweep with other options ({differ}); rerun with "
                              "those options and {resume} to continue it, or pass {fresh} to discard them")
    if not keep:
        shutil.rmtree(bdir, ignore_errors=True)
        if bdir.exists():
            raise LsdjaxError(f"{bdir}: cannot remove the old block files; remove the folder by hand")
    bdir.mkdir(parents=True, exist_ok=True)
    _write_meta(bdir, {"layout": META_LAYOUT, "fingerprint": fingerprint, "done": False, "options": options})
    return bdir


def finish_batches(bdir: Path) -> None:
    """Mark the run of ``bdir`` (from :func:`open_batches`) finished: a later run may replace its blocks unasked."""
    meta = json.loads((Path(bdir) / "meta.json").read_text())
    _write_meta(Path(bdir), {**meta, "done": True})


def _write_meta(bdir: Path, meta: dict) -> None:
    """``meta.json`` written whole under a temporary name, then renamed (one name per process: several may write at once)."""
    tmp = bdir / f"meta.json.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(meta, indent=1))
    os.replace(tmp, bdir / "meta.json")


def _differences(old, new: dict) -> str:
    """The options of ``old`` (a meta.json's) that differ from ``new``, as ``"n 24 (now 48), ..."`` (keys of both only)."""
    if not isinstance(old, dict):
        return "no readable meta.json: another version of lsdjax, or not a sweep's"
    diff = [f"{k} {old[k]!r} (now {new[k]!r})" for k in sorted(set(old) & set(new)) if old[k] != new[k]]
    return ", ".join(diff) if diff else "other parameter values in the same file"


def run_batches(samples, base, *, batch: int, out_dir: Path | None, resume: bool, progress=None, rtol: float = RTOL,
                process_index: int = 0, process_count: int = 1, wait_s: float = 86400.0, landing=None,
                envelope_samples: int = ENVELOPE_SAMPLES):
    """Simulate every sample, block by block, on all local devices; returns ``(outputs, ok, envelopes, t_env, n_devices)``.

    ``outputs`` is ``(n, len(OUTPUTS))``, ``ok`` ``(n,)`` (false where the solve failed),
    ``envelopes`` ``(min(n, envelope_samples), 2, len(t_env))``: main force [N] and stroke [m]
    of the first samples.  Blocks (see :func:`plan_blocks`) go ``len(jax.local_devices())`` at a
    time, one per device, dispatched asynchronously so the devices run concurrently.  With an
    ``out_dir`` each finished block is written to ``out_dir/.batches/block_K_W.npz``, and with
    ``resume`` existing block files are reused; ``out_dir=None`` keeps everything in memory.
    ``progress(done, total, failed)`` is called after each block.

    Several processes (hosts) share the work through the block files in a common ``out_dir``:
    process ``p`` of ``P`` computes the blocks ``k`` with ``k % P == p``.  Processes
    other than 0 return ``None`` after their share; process 0 then waits (up to ``wait_s``) for
    the others' block files and merges them.
    """
    import jax
    import jax.numpy as jnp

    from ..systems import Landing

    if not 0 <= process_index < process_count:
        raise LsdjaxError(f"process index {process_index} is outside 0..{process_count - 1}")
    if out_dir is None and (resume or process_count > 1):
        raise LsdjaxError("resuming and sharing the blocks between processes need an out_dir for the block files")
    n = len(samples.velocity_m_s)
    devices = jax.local_devices()
    landing, t_env = (Landing() if landing is None else landing), envelope_times()
    width, blocks = plan_blocks(samples.velocity_m_s, batch)
    program = _batch_program(_Constant(landing), _Constant(base), float(rtol))
    bdir = None if out_dir is None else Path(out_dir) / ".batches"
    if bdir is not None:
        bdir.mkdir(parents=True, exist_ok=True)
    n_env = min(n, envelope_samples)  # time histories kept: the first n_env samples
    outputs = np.full((n, len(OUTPUTS)), np.nan)
    ok = np.zeros(n, bool)
    env = np.zeros((n_env, 2, len(t_env)))
    done = np.zeros(len(blocks), bool)

    def path(k):
        return bdir / f"block_{k:06d}_{width}.npz"

    def take(k, data):
        idx = blocks[k]
        outputs[idx], ok[idx] = data["outputs"], data["ok"]
        env[idx[idx < n_env]] = data["series"]  # the block file keeps only these samples' histories
        done[k] = True
        if progress:
            progress(int(sum(len(blocks[j]) for j in np.flatnonzero(done))), n, int(np.sum(~ok[np.concatenate([blocks[j] for j in np.flatnonzero(done)])])))

    # blocks are dealt to processes by index alone (hosts may differ in their device counts),
    # then each process runs its own blocks one per local device at a time
    mine = [k for k in range(len(blocks)) if k % process_count == process_index]
    for group in (mine[i:i + len(devices)] for i in range(0, len(mine), len(devices))):
        if resume and all(path(k).exists() for k in group):
            for k in group:
                take(k, np.load(path(k)))
            continue
        futures = []
        for k, dev in zip(group, devices):  # one block per device, dispatched asynchronously
            idx = blocks[k]
            sel = np.concatenate([idx, np.full(width - len(idx), idx[-1])])  # pad a short block to the common width
            on = jax.sharding.SingleDeviceSharding(dev)
            futures.append(program({name: jax.device_put(jnp.asarray(v[sel]), on) for name, v in samples.damper.items()},
                                   jax.device_put(jnp.asarray(samples.velocity_m_s[sel]), on),
                                   jax.device_put(jnp.asarray(samples.upper_mass_kg[sel]), on)))
        for k, f in zip(group, futures):
            m = len(blocks[k])
            data = {"outputs": np.asarray(f[0])[:m], "ok": np.asarray(f[1])[:m], "series": np.asarray(f[2])[:m][blocks[k] < n_env]}
            if bdir is not None:  # written under a temporary name and renamed: a reader never sees half a file
                tmp = path(k).with_name(path(k).stem + ".tmp.npz")
                np.savez(tmp, **data)
                os.replace(tmp, path(k))
            take(k, data)
    if process_index != 0:
        return None
    deadline = time.monotonic() + wait_s
    while not done.all():  # the other processes' blocks
        for k in np.flatnonzero(~done):
            if path(k).exists():
                take(k, np.load(path(k)))
        if done.all():
            break
        if time.monotonic() > deadline:
            missing = np.flatnonzero(~done)
            owners = sorted({int(k % process_count) for k in missing})
            raise LsdjaxError(f"{len(missing)} block(s) of {bdir} never arrived (e.g. {path(missing[0]).name}) from process(es) {owners}")
        time.sleep(1.0)
    return outputs, ok, env, t_env, len(devices)
