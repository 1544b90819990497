"""lsdjax.optimize's pieces that need no model: the residual and Jacobian from one forward-mode pass."""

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
