"""The one interface every swappable physical effect implements.

An effect is a small ``eqx.Module`` that

* owns zero or more ODE states (``state_names``; initial values from
  :meth:`Effect.initial_state`),
* reads the quantities the system has computed so far from a context mapping
  ``ctx`` (kinematics, pressures, forces of the effects evaluated before it),
* returns additive contributions to named *ports* of the system (for example
  ``"damper_force_N"``) and the time derivative of its own states,
* optionally *modifies* the system's inputs before the system computes anything
  (:meth:`Effect.modify`): additive contributions to input ports such as the main
  strut's stroke, the aux strut's stroke, the ground penetration, a chamber's air
  content scale.  Candidate missing effects (joint freeplay, strut compliance,
  compliant ground, entrained-air release, ...) use this stage.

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


def _f64(x):
    return jnp.asarray(x, dtype=jnp.float64)


def parameter(default: float):
    """A float64 parameter field of an effect (traceable, so candidate effects can be fitted and vmapped)."""
    return eqx.field(converter=_f64, default=default)


class Effect(eqx.Module):
    """Base class of physical effects. Subclasses set the class variables and ``__call__``."""

    name: ClassVar[str] = "effect"
    equations: ClassVar[str] = ""  # the paper's equations, or "addition"
    ports: ClassVar[tuple[str, ...]] = ()  # ports the effect contributes to
    state_names: ClassVar[tuple[str, ...]] = ()
    state_scales: ClassVar[tuple[float, ...]] = ()  # characteristic magnitudes (solver norm); 1e-4 when empty

    def initial_state(self, params, ctx: Mapping[str, jnp.ndarray]) -> jnp.ndarray:
        """Initial values of the effect's own states (zeros by default)."""
        return jnp.zeros((len(self.state_names),))

    def __call__(self, ctx: Mapping[str, jnp.ndarray], state: jnp.ndarray, params) -> tuple[dict[str, jnp.ndarray], jnp.ndarray]:
        """Return ``(port contributions, d state / dt)``; by default none and zero rates."""
        return {}, jnp.zeros_like(state)

    def modify(self, ctx: Mapping[str, jnp.ndarray], state: jnp.ndarray, params) -> dict[str, jnp.ndarray]:
        """Additive contributions to the system's *input* ports, before it computes its forces (none by default).

        Reads only what the system knows before evaluating its effects (kinematics, states).
        """
        return {}

    def scale(self) -> jnp.ndarray:
        """Characteristic magnitudes of the effect's states for the solver's error norm."""
        if self.state_scales:
            return jnp.asarray(self.state_scales, dtype=jnp.float64)
        return jnp.full((len(self.state_names),), 1e-4)


def describe(effect: Effect) -> str:
    """One line naming an effect, its equations and ports (for --list style output)."""
    ports = ", ".join(effect.ports) or "-"
    states = ", ".join(effect.state_names) or "-"
    return f"{effect.name}: eqs {effect.equations}; ports {ports}; states {states}"


def apply_modifiers(effects, ctx: dict, states: Mapping[str, jnp.ndarray], params) -> dict:
    """Add every effect's :meth:`Effect.modify` contributions into ``ctx`` (input ports are additive)."""
    ctx = dict(ctx)
    for effect in effects:
        for port, value in effect.modify(ctx, states[effect.name], params).items():
            if port not in ctx:
                raise KeyError(f"effect {effect.name!r} modifies unknown input port {port!r}")
            ctx[port] = ctx[port] + value
    return ctx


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
