"""A learned residual term: a small neural network inside the vector field (an addition; not in the paper).

:class:`LearnedForce` is an :class:`~lsdjax.physics.Effect` whose contribution to one
port is

    F = force_scale_N * net(x / input_scales),    x = (ctx[name] for name in inputs)

with ``net`` a small ``eqx.nn.MLP`` (scalar output).  It is meant to be fitted
*together with* the physical parameters, so that structure the physics catalogue
does not explain shows up in the network, whose form is then stated by sparse
regression (:mod:`lsdjax.diagnose._discover`).

* ``stage="force"`` (default): the term is added to a force port in the post stage
  (:meth:`Effect.__call__`), e.g. ``damper_force_N`` (damper, compression positive)
  or ``body_force_N`` (3-DOF landing, upward force on the body).  The inputs may be
  any context key known at that point (damper: ``stroke_m``, ``velocity_m_s``,
  ``p1_Pa``, ``p2_Pa``, ``flow_m3_s``, ...).
* ``stage="input"``: the term is added to an *input* port before the system computes
  its forces (:meth:`Effect.modify`), e.g. ``orifice_linear_resistance_Pa_s_m3`` for a
  learned correction of the orifice flow law (extra pressure loss ``R(x) Q``).  The
  inputs must then be keys known before the forces (kinematics, pressures, flow).

The last layer of the network is initialised to zero, so the untrained term is exactly
zero: adding it changes nothing until it is trained.  ``input_scales`` and
``force_scale_N`` are fixed normalisations: the forward pass stops their gradients
(``jax.lax.stop_gradient``), so an optimiser over all inexact leaves trains only the
network's weights.

The effect has no ODE states.
"""

from __future__ import annotations

from .. import _x64  # noqa: F401  (float64)

from typing import Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp

from ._effect import Effect

_ACTIVATIONS = {"tanh": jnp.tanh, "softplus": jax.nn.softplus}


class LearnedForce(Effect):
    """``force_scale_N * net(inputs / input_scales)`` added to ``port`` (addition).

    Build with :meth:`LearnedForce.init`.  ``port`` and ``inputs`` are static (part of the
    model's structure, not trained); ``net`` is trained; ``input_scales`` and
    ``force_scale_N`` are fixed normalisations (their gradients are stopped).
    """

    name = "learned_residual"
    equations = "addition"

    port: str = eqx.field(static=True)
    inputs: tuple[str, ...] = eqx.field(static=True)
    input_scales: jnp.ndarray
    force_scale_N: jnp.ndarray
    net: eqx.nn.MLP
    stage: str = eqx.field(static=True, default="force")

    @property
    def ports(self) -> tuple[str, ...]:  # per instance, unlike the other effects' class variable
        return (self.port,)

    @classmethod
    def init(cls, port: str, inputs: Sequence[str], input_scales, force_scale_N, key, width: int = 16, depth: int = 2,
             activation: str = "tanh", stage: str = "force") -> "LearnedForce":
        """A neutral (exactly zero) learned term on ``port`` reading the context keys ``inputs``.

        ``input_scales``: one characteristic magnitude per input (the inputs are divided by
        it, so the network sees O(1) values); ``force_scale_N``: the output multiplier, a
        characteristic magnitude of the residual in the port's units; ``key``: a
        ``jax.random`` key for the hidden layers; ``width``/``depth``: the MLP's hidden
        width and number of hidden layers; ``activation``: ``"tanh"`` or ``"softplus"``;
        ``stage``: ``"force"`` or ``"input"`` (see the module docstring).
        """
        inputs = tuple(inputs)
        if not inputs:
            raise ValueError("LearnedForce needs at least one input")
        if activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, not {activation!r}")
        if stage not in ("force", "input"):
            raise ValueError(f"stage must be 'force' or 'input', not {stage!r}")
        scales = jnp.broadcast_to(jnp.asarray(input_scales, dtype=jnp.float64), (len(inputs),))
        if not bool(jnp.all(jnp.isfinite(scales) & (scales > 0))):
            raise ValueError(f"input_scales must be finite and positive, got {scales}")
        net = eqx.nn.MLP(len(inputs), "scalar", width, depth, activation=_ACTIVATIONS[activation], key=key, dtype=jnp.float64)
        last = net.layers[-1]
        net = eqx.tree_at(lambda m: (m.layers[-1].weight, m.layers[-1].bias), net,
                          (jnp.zeros_like(last.weight), jnp.zeros_like(last.bias)))
        return cls(port=port, inputs=inputs, input_scales=scales, force_scale_N=jnp.asarray(force_scale_N, dtype=jnp.float64),
                   net=net, stage=stage)

    def force(self, x: jnp.ndarray) -> jnp.ndarray:
        """The learned term at one point; ``x``: the inputs in order, shape ``(len(inputs),)``."""
        scales = jax.lax.stop_gradient(self.input_scales)
        return jax.lax.stop_gradient(self.force_scale_N) * self.net(x / scales)

    def _point(self, ctx: Mapping[str, jnp.ndarray]) -> jnp.ndarray:
        missing = [k for k in self.inputs if k not in ctx]
        if missing:
            raise KeyError(f"learned residual on {self.port!r}: input(s) {missing} not in the context (has {sorted(ctx)})")
        return jnp.stack([jnp.asarray(ctx[k], dtype=jnp.float64) for k in self.inputs])

    def __call__(self, ctx, state, params):
        if self.stage != "force":
            return {}, state
        return {self.port: self.force(self._point(ctx))}, state

    def modify(self, ctx, state, params):
        if self.stage != "input":
            return {}
        return {self.port: self.force(self._point(ctx))}

    def evaluate(self, features: Mapping[str, jnp.ndarray]) -> jnp.ndarray:
        """The learned term on arrays of context values (``features[name]`` for each input,
        all of one shape, e.g. saved outputs along a trajectory); vectorised with ``jax.vmap``.
        Returns an array of that shape (port units)."""
        missing = [k for k in self.inputs if k not in features]
        if missing:
            raise KeyError(f"evaluate: feature(s) {missing} missing (need {list(self.inputs)})")
        cols = jnp.broadcast_arrays(*(jnp.asarray(features[k], dtype=jnp.float64) for k in self.inputs))
        shape = cols[0].shape
        x = jnp.stack([c.reshape(-1) for c in cols], axis=-1)
        return jax.vmap(self.force)(x).reshape(shape)
