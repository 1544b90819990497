"""lsdjax.optimize's pieces that need no model: the residual and Jacobian from one forward-mode pass, the batched
Levenberg-Marquardt's resume and chunking."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lsdjax  # noqa: F401  (float64)
from lsdjax.optimize import levenberg_marquardt, value_and_jacfwd

from conftest import ROOT


def _residual(u, a):
    return jnp.stack([10.0 * (u[1] - u[0] ** 2), a * (1.0 - u[0]), jnp.sin(u[0] * u[1])])


def test_value_and_jacfwd_is_the_residual_and_jacfwd():
    u = jnp.asarray([0.3, -1.7])
    r, jac = value_and_jacfwd(_residual, u, 2.0)
    assert np.array_equal(np.asarray(r), np.asarray(_residual(u, 2.0)))
    assert np.allclose(np.asarray(jac), np.asarray(jax.jacfwd(_residual)(u, 2.0)), rtol=1e-14, atol=0)
    assert jac.shape == (3, 2)


def test_lm_history_starts_at_the_starting_cost_and_a_failed_start_stays_put():
    """The first step finds each member's starting cost (no separate evaluation): the history's first
    row is the cost at ``u0``; a member whose residual is not finite there is failed and not moved."""
    u0 = np.array([[-1.2, 1.0], [0.0, 0.0]])
    a = jnp.asarray([1.0, np.nan])
    res = levenberg_marquardt(_residual, u0, a, max_iterations=200)
    start = float(jnp.sum(_residual(jnp.asarray(u0[0]), 1.0) ** 2))
    # the same sum of squares, from the batched forward-mode program: equal to the last bits
    assert res.history[0][0] == pytest.approx(start, rel=1e-12) and not np.isfinite(res.history[0][1])
    assert list(res.failed) == [False, True] and np.array_equal(res.u[1], u0[1])
    assert res.converged[0] and res.cost[0] < 0.01 * start
    assert np.all(np.diff(res.history[:, 0]) <= 0)  # it never accepts a worse step
    # no iterations: the starting cost alone, from the cost function
    none = levenberg_marquardt(_residual, u0, a, max_iterations=0)
    assert none.iterations == 0 and none.history[0][0] == pytest.approx(start, rel=1e-12) and list(none.failed) == [False, True]


def test_equal_stage_problems_get_one_residual_function():
    """The fit's stages key their residual functions by value: an equal copy of the fixed parameters and
    the test machine gets the function made first (so its compiled step is reused), another value a new one."""
    import dataclasses

    import lsdjax as L
    from lsdjax.fit import _stages as St

    base = L.load_parameter_set(ROOT / "configs" / "paper.toml").parameters("mean")
    system = L.QuasiStatic()
    made = []

    def make():
        made.append(1)
        return lambda u, a: u

    f = St._stable(("test", ("x",)), make, base, system)
    copy = base.replace(damper=L.DamperParams(**{n: float(getattr(base.damper, n)) for n in L.IDENTIFIED}))
    assert St._stable(("test", ("x",)), make, copy, dataclasses.replace(system)) is f and len(made) == 1
    other = base.replace(damper=dataclasses.replace(base.damper, air_content=2e-3))
    assert St._stable(("test", ("x",)), make, other, system) is not f and len(made) == 2
    assert St._stable(("test", ("y",)), make, base, system) is not f and len(made) == 3


def test_lm_resumes_between_iterations_to_the_same_bits():
    """A batched LM stopped after 2 iterations and resumed from its checkpoint ends where an
    uninterrupted run ends, a member that failed (non-finite residual) staying failed."""
    import jax.numpy as jnp

    from lsdjax.optimize import levenberg_marquardt

    def residual(u, a):  # Rosenbrock as residuals; a member with a = nan fails
        return jnp.stack([10.0 * (u[1] - u[0] ** 2), a * (1.0 - u[0])])

    u0 = np.array([[-1.2, 1.0], [0.5, 0.5], [0.0, 0.0]])
    a = jnp.asarray([1.0, 1.0, np.nan])
    full = levenberg_marquardt(residual, u0, a, max_iterations=8)
    saved = []
    levenberg_marquardt(residual, u0, a, max_iterations=2, checkpoint=saved.append)
    resumed = levenberg_marquardt(residual, u0, a, max_iterations=8, state=saved[-1])
    assert np.array_equal(resumed.u, full.u) and np.array_equal(resumed.history, full.history, equal_nan=True)
    assert list(resumed.failed) == list(full.failed) == [False, False, True]


def test_lm_in_chunks_steps_only_the_unfinished_members_to_the_same_bits(monkeypatch):
    """Stepping the members two at a time in two threads, and only those not yet done, ends where one
    call over the whole batch ends (the members are independent problems), with fewer members
    stepped as they finish; a failed member is not stepped after the first call finds it failed."""
    import jax.numpy as jnp

    from lsdjax import optimize as O

    def residual(u, a):  # Rosenbrock as residuals; a member with a = nan fails
        return jnp.stack([10.0 * (u[1] - u[0] ** 2), a * (1.0 - u[0])])

    u0 = np.array([[-1.2, 1.0], [0.5, 0.5], [0.0, 0.0], [0.9, 0.8], [1.0, 1.0]])
    a = jnp.asarray([1.0, 1.0, np.nan, 1.0, 1.0])
    whole = O.levenberg_marquardt(residual, u0, a, max_iterations=30, chunk=None)
    stepped = []
    real = O.map_chunks

    def spy(fn, arrays, active, width, pool=None, shared=()):
        stepped.append(list(active))
        return real(fn, arrays, active, width, pool, shared)

    monkeypatch.setattr(O, "map_chunks", spy)
    chunked = O.levenberg_marquardt(residual, u0, a, max_iterations=30, chunk=2, workers=2)
    assert np.array_equal(chunked.u, whole.u) and np.array_equal(chunked.cost, whole.cost, equal_nan=True)
    assert np.array_equal(chunked.history, whole.history, equal_nan=True) and chunked.iterations == whole.iterations
    assert list(chunked.converged) == list(whole.converged) and list(chunked.failed) == [False, False, True, False, False]
    steps = stepped[1:]  # the first call steps every member (and finds its starting cost)
    assert stepped[0] == [0, 1, 2, 3, 4] and all(2 not in s for s in steps)
    assert all(set(b) <= set(a_) for a_, b in zip(steps, steps[1:])) and len(steps[-1]) < len(steps[0])
