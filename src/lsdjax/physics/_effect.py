"""The one interface every swappable physical effect implements.

An effect is a small ``eqx.Module`` that

* owns zero or more ODE states (``state_names``; initial values from
  :meth:`Effect.initial_state`),
* reads the quantities the system has computed so far from a context mapping
  ``ctx`` (kinematics, pressures, forces of the effects evaluated before it),
* returns additive contributions to named *ports* of the system (for example
  ``"damper_force_N"``) and the time derivative of its own states.

Systems (``lsdjax.systems``) evaluate their effects in order, adding each
effect's port contributions into the context, so a later effect can use an
earlier one's output (ground friction reads the ground normal force).  An
effect can be switched off by leaving it out, or replaced by another with the
same ports; candidate missing effects are added the same way.
"""

from __future__ import annotations

from typing import ClassVar, Mapping

import equinox as eqx
import jax.numpy as jnp


class Effect(eqx.Module):
    """Base class of physical effects. Subclasses set the class variables and ``__call__``."""

    name: ClassVar[str] = "effect"
    equations: ClassVar[str] = ""  # the paper's equations, or "addition"
    ports: ClassVar[tuple[str, ...]] = ()  # ports the effect contributes to
    state_names: ClassVar[tuple[str, ...]] = ()

    def initial_state(self, params, ctx: Mapping[str, jnp.ndarray]) -> jnp.ndarray:
        """Initial values of the effect's own states (zeros by default)."""
        return jnp.zeros((len(self.state_names),))

    def __call__(self, ctx: Mapping[str, jnp.ndarray], state: jnp.ndarray, params) -> tuple[dict[str, jnp.ndarray], jnp.ndarray]:
        """Return ``(port contributions, d state / dt)``."""
        raise NotImplementedError


def describe(effect: Effect) -> str:
    """One line naming an effect, its equations and ports (for --list style output)."""
    ports = ", ".join(effect.ports) or "-"
    states = ", ".join(effect.state_names) or "-"
    return f"{effect.name}: eqs {effect.equations}; ports {ports}; states {states}"


def apply_effects(effects, ctx: dict, states: Mapping[str, jnp.ndarray], params) -> tuple[dict, dict]:
    """Evaluate ``effects`` in order; each one's port contributions are added into ``ctx``.

    Returns ``(ctx, rates)`` with ``rates[effect.name]`` the derivative of its own states.
    """
    ctx = dict(ctx)
    rates = {}
    for effect in effects:
        contrib, rate = effect(ctx, states[effect.name], params)
        for port, value in contrib.items():
            ctx[port] = ctx.get(port, 0.0) + value  # ports are additive
        rates[effect.name] = rate
    return ctx, rates
