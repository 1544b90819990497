"""Main-body flexibility: one or two structural modes of the vehicle body (candidate missing effects).

Addition (not in the paper; the paper suspects "structural flexibility" for its remaining
acceleration mismatch).  The upper mass ``m_u`` (a quarter of the vehicle) is split into a
rigid part ``(1 - phi) m_u``, which carries the struts' joints and the accelerometer, and a
modal mass ``phi m_u`` joined to it by a spring-damper of natural frequency ``f`` and damping
ratio ``zeta``.  The modal mass is tracked in absolute coordinates ``(y_m, v_m)``::

    dv_m/dt = -w^2 (y_m - y_c) - 2 zeta w (v_m - v_c) - g,      w = 2 pi f
    F_body  = phi m_u (w^2 (y_m - y_c) + 2 zeta w (v_m - v_c))   (upward on the rigid part)

so the total mass and momentum are those of the rigid model, and ``phi = 0`` is the rigid
body exactly (the modal mass then feels the base motion but feeds nothing back).

The mode's shape at the accelerometer: the accelerometer reads ``(1 - s) a_rigid + s a_modal``,
``s`` the mode's participation where it is mounted (``accel_participation``; 0, the paper's
accelerometer on the rigid part; the dynamics do not change).  With ``phi`` near 0 and ``s > 0``
the same form is an accelerometer on a resonant bracket.

Signature: drops only (the quasi-static test has no body); an oscillation at about ``f``
(shifted by the coupling to the struts) after touchdown, strongest in the body acceleration,
also in the main and aux strut forces, in phase across all legs; amplitude grows with the
impact velocity.

A second mode (:class:`SecondBodyMode`) is another modal mass on its own spring-damper, in
parallel with the first (the modal representation of a body with two modes below the
recordings' band): the catalogue's ``second_body_mode``, which a diagnosis tries only together
with ``body_flexibility`` (its ``extends``).

:func:`spectral_start_hz` picks a mode's start frequency from a residual's spectral peaks (the
catalogue's start hints for both modes).
"""

from __future__ import annotations

from typing import ClassVar, Optional, Sequence

import jax.numpy as jnp
import numpy as np

from ._effect import Effect, parameter


class _Mode(Effect):
    """The dynamics shared by the body's modes (fields, name, ranges and signature in the final classes)."""

    equations: ClassVar[str] = "addition"
    ports: ClassVar[tuple[str, ...]] = ("upper_mass_kg", "body_force_N", "accel_participation", "accel_modal_m_s2")
    state_names: ClassVar[tuple[str, ...]] = ("modal_position_m", "modal_velocity_m_s")
    state_scales: ClassVar[tuple[float, ...]] = (1.0, 1.0)

    def initial_state(self, params, ctx):
        return jnp.stack([ctx["body_y_m"], ctx["body_v_m_s"]])

    def _spring(self, ctx, state):
        w = 2.0 * jnp.pi * self.frequency_hz
        return w * w * (state[0] - ctx["body_y_m"]) + 2.0 * self.damping_ratio * w * (state[1] - ctx["body_v_m_s"])

    def modify(self, ctx, state, params):
        return {"upper_mass_kg": -self.mass_fraction * params.vehicle.upper_mass_kg}

    def __call__(self, ctx, state, params):
        a = self._spring(ctx, state)  # modal spring force per unit modal mass
        force = self.mass_fraction * params.vehicle.upper_mass_kg * a
        modal_accel = -a - params.vehicle.gravity_m_s2
        s = self.accel_participation
        return ({"body_force_N": force, "accel_participation": s, "accel_modal_m_s2": s * modal_accel},
                jnp.stack([state[1], modal_accel]))


class BodyMode(_Mode):
    """One body mode: modal mass fraction ``phi``, frequency ``f`` (Hz), damping ratio ``zeta``, participation
    ``s`` at the accelerometer."""

    mass_fraction: jnp.ndarray = parameter(0.0)
    frequency_hz: jnp.ndarray = parameter(30.0)
    damping_ratio: jnp.ndarray = parameter(0.05)
    accel_participation: jnp.ndarray = parameter(0.0)

    name: ClassVar[str] = "body_mode"
    parameters: ClassVar[dict] = {
        "mass_fraction": (0.0, 0.5, 0.0, "-"),
        "frequency_hz": (5.0, 150.0, 30.0, "Hz"),
        "damping_ratio": (0.005, 0.5, 0.05, "-"),
        "accel_participation": (0.0, 1.0, 0.0, "-"),
    }
    signature: ClassVar[str] = ("drops only; a post-touchdown oscillation near the mode frequency, led by the body "
                                "acceleration and seen in the strut forces of all legs in phase")


class SecondBodyMode(_Mode):
    """A second body mode, above the first: the same dynamics (a modal mass ``phi_2 m_u`` on its own
    spring-damper, in parallel with the first mode's), its own states.  Addition.

    With both modes the rigid part keeps ``(1 - phi_1 - phi_2) m_u`` (each mode's ``upper_mass_kg``
    port is additive), so mass and momentum stay the rigid model's, and ``phi_2 = 0`` is the
    one-mode model's physics exactly (its two states change only the solver's step sequence).  Its frequency range starts at 40 Hz, above the first mode's
    concealment range (18-40 Hz), so the two do not trade places."""

    mass_fraction: jnp.ndarray = parameter(0.0)
    frequency_hz: jnp.ndarray = parameter(60.0)
    damping_ratio: jnp.ndarray = parameter(0.05)
    accel_participation: jnp.ndarray = parameter(0.0)

    name: ClassVar[str] = "second_body_mode"
    parameters: ClassVar[dict] = {
        "mass_fraction": (0.0, 0.3, 0.0, "-"),
        "frequency_hz": (40.0, 200.0, 60.0, "Hz"),
        "damping_ratio": (0.005, 0.5, 0.05, "-"),
        "accel_participation": (0.0, 1.0, 0.0, "-"),
    }
    signature: ClassVar[str] = ("with a first body mode: a second post-touchdown oscillation above the first's "
                                "frequency, led by the body acceleration, in phase across the legs")


def spectral_start_hz(peaks_hz: Sequence[float], lo_hz: float, hi_hz: float) -> Optional[float]:
    """A body mode's start frequency (Hz): the first of ``peaks_hz`` inside ``[lo_hz, hi_hz]``, else ``None``.

    Addition (a diagnosis's start value): an unmodelled mode leaves an oscillation near its
    frequency in the body acceleration's residual, so a peak of that residual's spectrum which
    stands out above the noise (``peaks_hz``, the diagnosis's) and lies in the band the mode can
    take starts the mode's fit next to its answer.
    """
    inside = [float(f) for f in peaks_hz if lo_hz <= f <= hi_hz]
    return inside[0] if inside else None


def uncoupled_frequency_hz(peak_hz: float, mass_fraction: float) -> float:
    """A body mode's own frequency ``f`` from the frequency ``f_peak`` at which the coupled system rings.

    Reconstruction for a start value.  The legs' own frequency (a liquid spring and a dashpot under a
    quarter vehicle: a few Hz, and at tens of Hz the rigid part's inertia far exceeds the damper's
    impedance) is far below the mode's, so the rigid part ``(1 - phi) m_u`` moves nearly freely
    and the two masses oscillate about their common centre with the reduced mass
    ``phi (1 - phi) m_u`` on the mode's spring ``k = phi m_u w^2``: ``f_peak = f / sqrt(1 - phi)``
    (``= f sqrt(1 + phi / (1 - phi))``), so ``f = f_peak sqrt(1 - phi)``.  ``phi = 0`` gives
    ``f = f_peak``; a base held fixed would ring at ``f`` itself (checked against simulated
    landings in ``tests/test_candidates_landing.py``).
    """
    return float(peak_hz) * float(np.sqrt(1.0 - float(mass_fraction)))
