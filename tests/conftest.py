"""Shared fixtures: one compiled function per system, JAX's persistent compilation cache."""

import os
from pathlib import Path

# Before equinox is imported: equinox's checks return NaN instead of calling back to Python, so the
# compiled solves can be stored in the persistent compilation cache below (see lsdjax/_x64.py).
os.environ.setdefault("EQX_ON_ERROR", "nan")

import jax  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
_CACHE = os.environ.get("LSDJAX_JAX_CACHE", str(ROOT / ".jax_cache"))
os.environ["LSDJAX_JAX_CACHE"] = _CACHE  # the notebooks' kernels and the CLI subprocesses share it
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import lsdjax as L  # noqa: E402
from lsdjax import _x64  # noqa: E402,F401  (float64 before any test makes an array)

DROP_TS = np.linspace(0.0, 0.5, 2501)


@pytest.fixture(scope="session")
def paper_set():
    return L.load_parameter_set(ROOT / "configs" / "paper.toml")


@pytest.fixture(scope="session")
def mean_params(paper_set):
    return paper_set.parameters("mean")


@pytest.fixture(scope="session")
def drop_fn():
    """jit-compiled full drop of the default 3-DOF model, saved at 5 kHz over 0-0.5 s."""
    system = L.Landing()
    ts = jnp.asarray(DROP_TS)

    @jax.jit
    def run(p, h):
        return L.solve(system, p, system.initial_state(p, h), 0.0, 0.5, ts)

    return run


@pytest.fixture(scope="session")
def drops(drop_fn, mean_params):
    """Outputs (numpy) of the mean damper's drops, conditions 1 (0.04 m) and 2 (0.10 m)."""
    out = {}
    for cond, h in ((1, 0.04), (2, 0.10)):
        sol = L.check(drop_fn(mean_params, h), f"drop condition {cond}")
        out[cond] = {k: np.asarray(v) for k, v in sol.outputs.items() if k != "state"}
        out[cond]["state"] = jax.tree_util.tree_map(np.asarray, sol.outputs["state"])
        out[cond]["t"] = DROP_TS
    return out


@pytest.fixture(scope="session")
def qs_fn():
    system = L.QuasiStatic()
    ts = jnp.linspace(380.0, 760.0, 11401)

    @jax.jit
    def run(p):
        return L.solve(system, p, system.initial_state(p), 0.0, 760.0, ts, L.SolverConfig(dt0=1e-3, max_steps=100_000), jump_ts=system.jump_times())

    return run


def run_fit(*args, timeout=900):
    """``python -m lsdjax.fit`` in a subprocess sharing the tests' compilation cache."""
    import subprocess
    import sys

    env = dict(os.environ, LSDJAX_JAX_CACHE=_CACHE)
    return subprocess.run([sys.executable, "-m", "lsdjax.fit", *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout, env=env)


@pytest.fixture(scope="session")
def fitted(tmp_path_factory, worker_id):
    """One fit of the bundled campaign (all dampers), shared by the fit and diagnosis tests.

    Under pytest-xdist the workers of one run share it: the first to ask runs the fit in the run's
    common temporary folder while the others wait on a lock, then read its outputs (the fit takes
    minutes; each worker would otherwise repeat it)."""
    import fcntl
    from types import SimpleNamespace

    # no xdist: this process's own folder; under xdist one folder per test run, common to its workers
    shared = (tmp_path_factory.mktemp("fit") if worker_id == "master"
              else tmp_path_factory.getbasetemp().parent / "shared_fit")
    shared.mkdir(exist_ok=True)
    out = shared / "out"
    with open(shared / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (shared / "returncode").exists():
            r = run_fit("--dampers", "all", "--out", out)
            (shared / "stderr").write_text(r.stderr)
            (shared / "stdout").write_text(r.stdout)
            (shared / "returncode").write_text(str(r.returncode))
        r = SimpleNamespace(returncode=int((shared / "returncode").read_text()), stderr=(shared / "stderr").read_text(),
                            stdout=(shared / "stdout").read_text())
    assert r.returncode == 0, r.stderr[-3000:]
    return out, r
