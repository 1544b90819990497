"""The Rosenbrock-W landing solver (ROS34PW2): order, W-method property, stiffness, accuracy."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lsdjax as L


def _oscillator(t, y, args):
    """A forced, weakly nonlinear oscillator (non-autonomous, so df/dt enters the stages)."""
    return jnp.array([y[1], -y[0] + 0.3 * jnp.cos(2.0 * t) - 0.1 * y[1] ** 3])


Y0 = jnp.array([1.0, 0.0])
TS = jnp.array([0.77, 2.0])


@pytest.fixture(scope="module")
def oscillator_reference():
    sol = diffrax.diffeqsolve(diffrax.ODETerm(_oscillator), diffrax.Dopri8(), 0.0, 2.0, 1e-3, Y0, saveat=diffrax.SaveAt(ts=TS),
                              stepsize_controller=diffrax.PIDController(rtol=1e-13, atol=1e-13), max_steps=100_000)
    return np.asarray(sol.ys)


class _ZeroW(L.ROS34PW2):
    def jacobian(self, f, t0, y0f):
        _, dfdt = super().jacobian(f, t0, y0f)
        return jnp.zeros((y0f.shape[0],) * 2), dfdt


class _SkewedW(L.ROS34PW2):
    def jacobian(self, f, t0, y0f):
        w, dfdt = super().jacobian(f, t0, y0f)
        return 1.7 * w + 0.3, dfdt


def _observed_orders(solver, reference):
    end, dense = [], []
    for n in (10, 20, 40, 80):
        sol = diffrax.diffeqsolve(diffrax.ODETerm(_oscillator), solver, 0.0, 2.0, 2.0 / n, Y0, saveat=diffrax.SaveAt(ts=TS), max_steps=1000)
        end.append(np.max(np.abs(np.asarray(sol.ys[1]) - reference[1])))
        dense.append(np.max(np.abs(np.asarray(sol.ys[0]) - reference[0])))
    end, dense = np.array(end), np.array(dense)
    return np.log2(end[:-1] / end[1:]), dense


@pytest.mark.parametrize("solver", [L.ROS34PW2(), _ZeroW(), _SkewedW()], ids=["exact", "zero", "skewed"])
def test_ros34pw2_is_third_order_whatever_w(solver, oscillator_reference):
    """A W-method: third order with the exact Jacobian, with none (W = 0) and with a wrong one."""
    orders, dense = _observed_orders(solver, oscillator_reference)
    assert np.all((orders > 2.85) & (orders < 3.3)), orders
    # the dense output (between the steps) converges at least at second order
    assert dense[-1] < dense[0] / 4.0 ** 3, dense


def test_ros34pw2_is_stable_on_a_very_stiff_problem():
    """Prothero-Robinson, lambda = -1e6, ten steps of 0.2 s: accurate where an explicit method explodes."""
    lam = -1e6

    def vf(t, y, args):
        return lam * (y - jnp.sin(t)) + jnp.cos(t)

    def run(solver):
        return float(diffrax.diffeqsolve(diffrax.ODETerm(vf), solver, 0.0, 2.0, 0.2, jnp.array([0.0]), max_steps=100).ys[-1, 0])

    assert abs(run(L.ROS34PW2()) - np.sin(2.0)) < 1e-8
    assert not abs(run(diffrax.Tsit5()) - np.sin(2.0)) < 1.0


@pytest.mark.slow
def test_ros34pw2_gradient_converges_at_third_order():
    """Differentiating through the W-method (its W held out of the gradient) applies the same
    third-order method to the sensitivity equation: the gradient converges to the exact one at
    third order (it is not the exact derivative of the discrete solution, whose W depends on k)."""
    def vf(t, y, args):
        return jnp.array([y[1], -args * y[0] - 0.1 * y[1] ** 3])

    def end_value(k, solver, dt, controller=diffrax.ConstantStepSize()):
        return diffrax.diffeqsolve(diffrax.ODETerm(vf), solver, 0.0, 2.0, dt, Y0, args=k, stepsize_controller=controller,
                                   max_steps=100_000).ys[-1, 0]

    exact = float(jax.grad(end_value)(1.3, diffrax.Dopri8(), 1e-3, diffrax.PIDController(rtol=1e-12, atol=1e-12)))
    errors = np.array([abs(float(jax.grad(end_value)(1.3, L.ROS34PW2(), dt)) - exact) for dt in (0.04, 0.02, 0.01)])
    orders = np.log2(errors[:-1] / errors[1:])
    assert np.all(orders > 2.7), (errors, orders)
    assert errors[-1] < 2e-7 * abs(exact)


@pytest.fixture(scope="module")
def paper_sets():
    return L.load_parameter_set(L.params.default_config_path())


@pytest.mark.slow
@pytest.mark.parametrize("which,height_m", [("mean", 0.04), ("4", 0.10)])
def test_landing_solver_matches_a_tight_solution(paper_sets, which, height_m):
    """The landing solver: main force, stroke and aux force within 1e-3 RRMS of a tight Dopri8
    solution, in under 35 % of the explicit reference's steps."""
    p = paper_sets.parameters(which)
    fast = L.Simulation(p, solver=L.LANDING_SOLVER).drop(height_m)
    tight = L.Simulation(p, solver=L.SolverConfig(solver="dopri8", rtol=1e-11, atol=1e-13, max_steps=50_000)).drop(height_m)
    explicit = L.Simulation(p, solver=L.SolverConfig()).drop(height_m)
    for key in ("main_force_N", "stroke_m", "aux_force_N"):
        rrms = np.sqrt(np.mean((fast[key] - tight[key]) ** 2)) / np.sqrt(np.mean(tight[key] ** 2))
        assert rrms < 1e-3, (key, rrms)
    assert int(fast["num_steps"]) < 0.35 * int(explicit["num_steps"]), (fast["num_steps"], explicit["num_steps"])
