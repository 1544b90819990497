"""The local damper model: the damper driven by a prescribed stroke history.

As the paper does in section 4.3 (Fig 10), the measured stroke and its
velocity (both from the Savitzky-Golay filter) drive the damper model directly;
the output is the damper force.  Both inputs are interpolated with cubic
Hermite splines (``diffrax.CubicInterpolation``), so the vector field is smooth
in time.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax.numpy as jnp

from .damper import HYDRAULIC_SCALE, DamperModel, damper_rates


class LocalDamper(eqx.Module):
    """Damper states driven by interpolated ``stroke_m(t)`` and ``velocity_m_s(t)``."""

    stroke: diffrax.CubicInterpolation
    velocity: diffrax.CubicInterpolation
    model: DamperModel = DamperModel()
    quasi_static: bool = eqx.field(static=True, default=False)

    @classmethod
    def from_samples(cls, time_s, stroke_m, velocity_m_s, model: DamperModel = DamperModel(), quasi_static=False):
        """Build the interpolants from sampled inputs (uniform or not)."""
        t = jnp.asarray(time_s, dtype=jnp.float64)
        s = jnp.asarray(stroke_m, dtype=jnp.float64)
        v = jnp.asarray(velocity_m_s, dtype=jnp.float64)
        cs = diffrax.backward_hermite_coefficients(t, s)
        cv = diffrax.backward_hermite_coefficients(t, v)
        return cls(diffrax.CubicInterpolation(t, cs), diffrax.CubicInterpolation(t, cv), model, quasi_static)

    def exponent(self, params):
        c = params.constants
        return c.polytropic_exponent_quasi_static if self.quasi_static else c.polytropic_exponent_dynamic

    def initial_state(self, params):
        hyd, eff = self.model.initial_state(params)
        return {"hyd": hyd, "effects": eff}

    def scale(self, params):
        return {"hyd": jnp.asarray(HYDRAULIC_SCALE), "effects": {e.name: e.scale() for e in self.model.effects}}

    def rates(self, t, y, params):
        s, v = self.stroke.evaluate(t), self.velocity.evaluate(t)
        dhyd, deff, out = damper_rates(self.model, params, y["hyd"], y["effects"], s, v, self.exponent(params))
        out = dict(out, stroke_m=s, velocity_m_s=v)
        return {"hyd": dhyd, "effects": deff}, out
