"""Leg/strut bending compliance in series with the damper (a candidate missing effect).

Addition.  The structure between the body joint and the footpad (strut tubes, lugs, the
leg's bending) deflects under the strut load, so the footpad approaches the body by more
than the damper strokes.  A massless compliance ``c`` (m/N) in series with the damper::

    s_damper = s_geometric - c F_p

with ``F_p = A_P1 (P1 - Patm) - A_P2 (P2 - Patm)`` the damper's hydraulic force.  The damper
velocity follows exactly from the pressure equations (see
:func:`lsdjax.systems.damper.damper_rates`), so no state and no fast mode is added.  The seal
friction (a few per cent of the load) is left out of the deflection: including it would make
the damper's velocity implicit in itself.  ``c = 0`` is the rigid strut exactly.

Signature (measured, 0.10 m drop, ``c = 1e-6`` m/N, ``tests/test_candidates_landing.py``):
drops only; the touchdown spike of the body acceleration is halved (35 against 71 m/s^2: the
compliant leg cushions the impact), the peak main force is 2.6 % higher and 9 ms later, the
damper's peak stroke 0.5 mm larger; the strut shortens ``c F_p`` (4 mm at the peak) more than
the damper strokes; every leg, both conditions; the stroke-driven local damper model does not
see it at all.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from ._effect import Effect, parameter


class StrutCompliance(Effect):
    """Series compliance ``c`` (m/N) of the main strut's structure."""

    compliance_m_N: jnp.ndarray = parameter(0.0)

    name: ClassVar[str] = "strut_compliance"
    equations: ClassVar[str] = "addition"
    ports: ClassVar[tuple[str, ...]] = ("main_series_compliance_m_N",)
    parameters: ClassVar[dict] = {"compliance_m_N": (0.0, 2.0e-6, 0.0, "m/N")}
    signature: ClassVar[str] = ("drops only; touchdown acceleration spike halved, peak force a few per cent higher and later, "
                                "damper stroke slightly larger, every leg; invisible to the stroke-driven local damper model")

    def modify(self, ctx, state, params):
        return {"main_series_compliance_m_N": self.compliance_m_N}
