"""Rosenbrock-W solvers for diffrax: linearly implicit, one Jacobian and one factorisation per step.

The landing's fastest mode (the 4.2 kg footpad on the damper's chamber-1 liquid and the steel
aux strut: 2-3.5 kHz, lightly damped) bounds an explicit method's step to about 0.13 ms
whatever the tolerance (``benchmarks/step_profile.py``).  A Rosenbrock method solves
one linear system per stage with the matrix ``I/(h gamma) - W`` (``W`` the Jacobian of the
vector field at the step's start) and needs no Newton iteration, so its cost per step is
fixed and its step follows the accuracy asked for.

``ROS34PW2`` (Rang & Angermann, BIT 45, 2005) is a *W-method*: its order conditions hold
for any matrix ``W``, not only the exact Jacobian.  Two consequences are used here:

* ``W`` is held out of differentiation (``jax.lax.stop_gradient``).  Differentiating a step
  then differentiates the same W-method applied to the sensitivity equations (the
  augmented system's ``W`` is block-diagonal, which a W-method allows), so the derivative
  of a solve converges at the method's order without second derivatives of the vector field.
* ``W`` need not be exact: here it is the exact Jacobian at each step's start, but a Jacobian
  kept over several steps would not lower the order (not used: under ``vmap`` the branch that
  skips it is computed anyway).

Stages, in the transformed variables ``u_i = sum_j Gamma_ij k_j`` (Hairer & Wanner, *Solving
ODEs II*, section IV.7): ``(I/(h gamma) - W) u_i = f(t0 + c_i h, y0 + sum_j a_ij u_j)
+ sum_j (C_ij / h) u_j + h g_i df/dt``.  The method is stiffly accurate; the difference to its
embedded second-order solution is the error estimate.  The dense output is a second-order polynomial in the stage increments (see
:func:`_transformed`).
"""

from __future__ import annotations

from typing import Callable, ClassVar

import diffrax
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from jax.flatten_util import ravel_pytree


def _transformed(alpha, gamma_matrix, b, b_embedded):
    """Transformed coefficients from the standard tableau ``(alpha, Gamma, b, b^)``.

    Returns ``(a, C, m, m_embedded, c, g, gamma, dense)``: the stage and solution weights in
    the transformed variables, the stage times ``c_i``, the row sums ``g_i`` of ``Gamma``
    (the ``df/dt`` weights) and the dense output's weights ``dense`` (2 x stages), with
    ``y(t0 + s h) = y0 + s (dense[0] . u) + s^2 (dense[1] . u)``.

    The dense output (a construction of this module) is a combination of the stage
    increments only, never of a raw ``f`` evaluation, so a stiff component the method has
    damped stays damped between the steps (a Hermite cubic through ``f(y0)`` and ``f(y1)``
    would carry ``h lambda`` times its small residue).  Its weights ``b_i(s) = s p_i + s^2
    (b_i - p_i)`` meet the W-method's conditions to second order at every ``s``: ``sum b_i(s)
    = s``, ``sum b_i(s) c_i = s^2/2`` and ``sum b_i(s) g_i = 0`` (any ``W``), given the
    method's own ``sum b_i = 1``, ``sum b_i c_i = 1/2``, ``sum b_i g_i = 0``; ``p`` is the
    least-norm solution of ``sum p_i = 1``, ``sum p_i c_i = sum p_i g_i = 0``.
    """
    alpha, G = np.asarray(alpha, float), np.asarray(gamma_matrix, float)
    b, b_embedded = np.asarray(b, float), np.asarray(b_embedded, float)
    gamma = G[0, 0]
    Ginv = np.linalg.inv(G)
    c, g = alpha.sum(axis=1), G.sum(axis=1)
    conditions = np.vstack([np.ones_like(c), c, g])
    p = np.linalg.lstsq(conditions, np.array([1.0, 0.0, 0.0]), rcond=None)[0]
    dense = np.vstack([p, b - p]) @ Ginv
    return alpha @ Ginv, np.diag(1.0 / np.diag(G)) - Ginv, b @ Ginv, b_embedded @ Ginv, c, g, gamma, dense


# ROS34PW2 (Rang & Angermann 2005): alpha_ij, gamma_ij, b_i and the embedded b^_i.
_G = 4.3586652150845900e-01
_TABLEAU = _transformed(
    alpha=[[0.0, 0.0, 0.0, 0.0],
           [8.7173304301691801e-01, 0.0, 0.0, 0.0],
           [8.4457060015369423e-01, -1.1299064236484185e-01, 0.0, 0.0],
           [0.0, 0.0, 1.0, 0.0]],
    gamma_matrix=[[_G, 0.0, 0.0, 0.0],
                  [-8.7173304301691801e-01, _G, 0.0, 0.0],
                  [-9.0338057013044082e-01, 5.4180672388095326e-02, _G, 0.0],
                  [2.4212380706095346e-01, -1.2232505839045147e+00, 5.4526025533510214e-01, _G]],
    b=[2.4212380706095346e-01, -1.2232505839045147e+00, 1.5452602553351020e+00, _G],
    b_embedded=[3.7810903145819369e-01, -9.6042292212423178e-02, 0.5, 2.1793326075422950e-01],
)


class RosenbrockInterpolation(diffrax.AbstractLocalInterpolation):
    """The second-order, stiffly safe dense output ``y(t0 + s h) = y0 + s r1 + s^2 r2``."""

    t0: float
    t1: float
    y0: object
    r1: object
    r2: object

    def evaluate(self, t0, t1=None, left=True):
        del left
        if t1 is not None:
            return jax.tree_util.tree_map(lambda a, b: a - b, self.evaluate(t1), self.evaluate(t0))
        s = (t0 - self.t0) / (self.t1 - self.t0)
        return jax.tree_util.tree_map(lambda y0, r1, r2: y0 + s * (r1 + s * r2), self.y0, self.r1, self.r2)


class ROS34PW2(diffrax.AbstractAdaptiveSolver):
    """ROS34PW2: a stiffly accurate, L-stable Rosenbrock-W method of order 3 (embedded order 2).

    For an :class:`diffrax.ODETerm`.  ``W`` is the exact Jacobian at each step's start
    (``jax.jacfwd``), excluded from differentiation (see the module docstring).
    """

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar[Callable[..., RosenbrockInterpolation]] = RosenbrockInterpolation

    def order(self, terms):
        return 3

    def init(self, terms, t0, t1, y0, args):
        return None

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def jacobian(self, f, t0, y0f):
        """``(W, df/dt)`` at the step's start: the exact Jacobian and time derivative (one forward pass)."""
        n = y0f.shape[0]
        jac = jax.jacfwd(lambda ty: f(ty[n], ty[:n]))(jnp.concatenate([y0f, jnp.asarray(t0, y0f.dtype)[None]]))
        return jac[:, :n], jac[:, n]

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        a, C, m, m_emb, c, g, gamma, dense_w = _TABLEAU
        y0f, unravel = ravel_pytree(y0)
        n = y0f.shape[0]
        h = t1 - t0

        def field(fargs):
            return lambda t, yf: ravel_pytree(terms.vf(t, unravel(yf), fargs))[0]

        f = field(args)
        # W-method: W is computed from values held out of differentiation, so no tangent (forward
        # mode) or cotangent (reverse mode) ever flows through the Jacobian's own computation
        W, dfdt = self.jacobian(field(jax.lax.stop_gradient(args)), jax.lax.stop_gradient(t0), jax.lax.stop_gradient(y0f))
        eye = jnp.eye(n, dtype=y0f.dtype)
        # the stages share one matrix: its inverse turns each stage's solve into a matrix-vector
        # product, written as a broadcast sum (XLA fuses it; a 13x13 dot call costs more on CPU)
        inv = jsl.lu_solve(jsl.lu_factor(eye / (h * gamma) - W), eye)
        a_, C_, c_, g_ = (jnp.asarray(x) for x in (a, C, c, g))

        # the four stages in one loop, so the vector field is traced once here (and once in the
        # Jacobian); no f(y1) is carried over, so a jump in the vector field needs no special case
        def stage(i, us):
            yi = y0f + jnp.sum(a_[i][:, None] * us, axis=0)
            rhs = f(t0 + c_[i] * h, yi) + jnp.sum(C_[i][:, None] * us, axis=0) / h + (h * g_[i]) * dfdt
            return us.at[i].set(jnp.sum(inv * rhs[None, :], axis=1))

        us = jax.lax.fori_loop(0, 4, stage, jnp.zeros((4, n), dtype=y0f.dtype))
        y1f = y0f + jnp.sum(jnp.asarray(m)[:, None] * us, axis=0)
        err = jnp.sum(jnp.asarray(m - m_emb)[:, None] * us, axis=0)
        y1 = unravel(y1f)
        dense = dict(y0=y0, r1=unravel(jnp.sum(jnp.asarray(dense_w[0])[:, None] * us, axis=0)),
                     r2=unravel(jnp.sum(jnp.asarray(dense_w[1])[:, None] * us, axis=0)))
        return y1, unravel(err), dense, None, diffrax.RESULTS.successful
