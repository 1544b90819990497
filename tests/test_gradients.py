"""jax.grad through diffrax against central finite differences, every identified parameter.

Tight solver tolerances (rtol 1e-10) make the finite differences meaningful:
with step h = 1e-3 x the central-difference truncation error is O(h^2) ~ 1e-6
relative, and the solver noise ~ rtol / h ~ 1e-7.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lsdjax as L

# finite differences and sharp references through whole landings (minutes): CI runs them, the fast tier skips them
pytestmark = pytest.mark.slow

NAMES = [f.name for f in dataclasses.fields(L.DamperParams)]
TIGHT = L.SolverConfig(rtol=1e-10, atol=1e-12, max_steps=50_000)


def _bump(d, name, dx):
    values = {n: getattr(d, n) for n in NAMES}
    values[name] = values[name] + dx
    return L.DamperParams(**values)


def _compare(loss, d0, rel=1e-4):
    grad = jax.jit(jax.grad(loss))(d0)
    f = jax.jit(loss)
    for name in NAMES:
        x = float(getattr(d0, name))
        h = 1e-3 * abs(x)
        fd = float((f(_bump(d0, name, h)) - f(_bump(d0, name, -h))) / (2 * h))
        ad = float(getattr(grad, name))
        assert np.isfinite(ad), name
        if fd == 0.0:
            assert ad == 0.0, name
        else:
            assert abs(ad - fd) <= rel * abs(fd), f"{name}: autodiff {ad!r} vs finite difference {fd!r}"
    return grad


def test_drop_loss_gradient(mean_params):
    """Loss on the main-strut force over the touchdown and compression (0.08-0.15 s, drop 0.04 m)."""
    system = L.Landing()
    ts = jnp.linspace(0.08, 0.15, 141)

    def loss(d):
        p = mean_params.replace(damper=d)
        sol = L.solve(system, p, system.initial_state(p, 0.04), 0.0, 0.15, ts, TIGHT)
        return jnp.mean((sol.outputs["main_force_N"] / 1000.0) ** 2)

    grad = _compare(loss, mean_params.damper)
    assert all(float(getattr(grad, n)) != 0.0 for n in NAMES)  # every parameter matters in a drop


def test_drop_loss_gradient_landing_solver(mean_params):
    """The same loss through the landing solver (ROS34PW2, W held out of the gradient) at rtol 1e-8."""
    import dataclasses

    system = L.Landing()
    ts = jnp.linspace(0.08, 0.15, 141)
    cfg = dataclasses.replace(L.LANDING_SOLVER, rtol=1e-8, atol=1e-10, max_steps=50_000)

    def loss(d):
        p = mean_params.replace(damper=d)
        sol = L.solve(system, p, system.initial_state(p, 0.04), 0.0, 0.15, ts, cfg)
        return jnp.mean((sol.outputs["main_force_N"] / 1000.0) ** 2)

    _compare(loss, mean_params.damper)


def test_quasi_static_loss_gradient(mean_params):
    """Loss on the quasi-static force over the first compression and reversal (0-230 s)."""
    system = L.QuasiStatic()
    ts = jnp.linspace(150.0, 230.0, 241)

    def loss(d):
        p = mean_params.replace(damper=d)
        sol = L.solve(system, p, system.initial_state(p), 0.0, 230.0, ts, TIGHT.__class__(rtol=1e-10, atol=1e-12, dt0=1e-3, max_steps=100_000), jump_ts=system.jump_times(1))
        return jnp.mean((sol.outputs["damper_force_N"] / 1000.0) ** 2)

    grad = _compare(loss, mean_params.damper)
    assert float(grad.discharge_coefficient) == 0.0  # the orifice plays no part at 0.2 mm/s
