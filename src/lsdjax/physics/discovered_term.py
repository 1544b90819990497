"""A discovered term: a sparse sum of library functions at one place of the model (an addition; not in the paper).

Beyond the catalogue, a diagnosis asks *where* physics is missing and *what form* it has.  Each
:class:`Place` is one spot where the paper's model can be incomplete, with a library of candidate
:class:`Term` functions of that place's own states:

==============  =========================================  ===========================================
place           where the term enters                      its states
==============  =========================================  ===========================================
damper_force    the damper's force (``damper_force_N``)    stroke ``s``, stroke rate ``v``
orifice_law     the orifice's pressure loss (eq 11-13)     flow ``Q``, stroke ``s``
chamber_law     the chambers' compliance (eq 10)           chamber pressure ``p``
seal_friction   the seal's friction force (eqs 31-34)      stroke rate ``v``, chamber gauge pressures
body_balance    the body's force balance (eq 1)            body velocity ``v_c``, strut shortening
ground_contact  the footpad's normal force (eq 36)         penetration ``d``, its rate ``dd``
transducers     what the transducers read                  the recorded channels
==============  =========================================  ===========================================

:class:`DiscoveredTerm` holds one place's surviving terms and their coefficients and adds
``sum_j c_j phi_j(states)`` to that place's port; all coefficients zero add exactly nothing (the
paper's model), so a diagnosis linearises the model about it, one column per term
(:mod:`lsdjax.diagnose`).  Coefficients are in physical units: the port's unit over the term's.
:class:`DiscoveredSensorTerm` is the transducers' place, an observation model on the recorded
channels like :mod:`lsdjax.physics.transducer`'s.

Each term carries the sentence that reads it (:meth:`Term.reading`): the mechanism a hydraulics or
landing-gear engineer would recognise in that form, for either sign of its coefficient.
"""

from __future__ import annotations

from .. import _x64  # noqa: F401  (float64)

import dataclasses
from typing import Callable, Mapping

import equinox as eqx
import jax.numpy as jnp

from . import smooth
from ._effect import Effect

__all__ = ["Term", "Place", "PLACES", "DiscoveredTerm", "DiscoveredSensorTerm", "discovered_effect"]

V_WIDTH_M_S = 1.0e-3  # width of the smooth direction switches (sign, positive part) of a stroke rate or body velocity
D_WIDTH_M = 1.0e-5  # width of the smooth contact switch of the ground terms
P_REF_PA = 1.0e7  # pressure scale of the chamber law's growing term (10 MPa: the order of the drops' peak pressure)
P0_PA = 1.0e5  # pressure scale of the chamber law's gas-like term (about the atmosphere's)


@dataclasses.dataclass(frozen=True)
class Term:
    """One library function of a place.

    ``name``: the form, in the place's symbols (``"v*|v|"``); ``unit``: the unit of its value;
    ``fn(ctx) -> array``: its value from the context (with ``atmospheric_pressure_Pa`` added, for gauge
    pressures), or, for the transducers, the recorded channels, or, for the chamber law, a chamber's pressure; ``more`` / ``less``: what a positive / negative coefficient means physically
    (sentences without a full stop); ``channel``: the recorded channel a transducer term adds to.
    """

    name: str
    unit: str
    fn: Callable[[Mapping], jnp.ndarray]
    more: str
    less: str
    channel: str = ""

    def reading(self, coefficient: float) -> str:
        """The mechanism the term names, for the sign of ``coefficient``."""
        return self.more if coefficient >= 0 else self.less


@dataclasses.dataclass(frozen=True)
class Place:
    """Where a discovered term enters: ``where`` (``"damper"``, ``"landing"`` or ``"sensors"``),
    ``stage`` (``"force"``: added to a force port after the system's own forces; ``"input"``: to an
    input port before them; ``"observe"``: to recorded channels), ``ports`` (several when one term
    acts on each chamber alike), ``target`` and ``unit`` (what the terms add up to), ``symbols``
    (symbol -> the context key it stands for) and the library ``terms``."""

    name: str
    title: str
    where: str
    stage: str
    ports: tuple[str, ...]
    target: str
    unit: str
    symbols: Mapping[str, str]
    terms: tuple[Term, ...]
    free_fall: bool = False  # its terms act in the free fall before touchdown too (a drop is then integrated from the release)

    def term(self, name: str) -> Term:
        for t in self.terms:
            if t.name == name:
                return t
        raise KeyError(f"place {self.name!r} has no term {name!r}; it has {[t.name for t in self.terms]}")


def _sgn(x):
    return smooth.sign(x, V_WIDTH_M_S)


def _pos(x):
    return smooth.positive_part(x, V_WIDTH_M_S) - V_WIDTH_M_S * jnp.log(2.0)  # exactly 0 at x = 0


def _contact(d):
    return smooth.gated_positive(d, D_WIDTH_M)


def _in_contact(d):
    return smooth.step(d, D_WIDTH_M)  # the smooth contact switch H(d): 0 in flight, 1 in contact


_DAMPER_FORCE = Place(
    "damper_force", "the damper's force", "damper", "force", ("damper_force_N",), "F", "N",
    {"s": "stroke_m", "v": "velocity_m_s"},
    (
        Term("v", "m/s", lambda c: c["velocity_m_s"],
             "a damping force in proportion to the stroke rate: a laminar (viscous) loss or drag the model lacks",
             "less linear damping than the model has: its viscous loss is too large"),
        Term("v*|v|", "m^2/s^2", lambda c: c["velocity_m_s"] * jnp.abs(c["velocity_m_s"]),
             "a damping force growing as v|v|: a second turbulent (orifice-like) loss, a bypass or valve restriction",
             "less quadratic damping than the model has: the orifice passes more flow than modelled (a larger area or Cd)"),
        Term("v^3", "m^3/s^3", lambda c: c["velocity_m_s"] ** 3,
             "damping growing with the cube of the stroke rate: a loss that stiffens at high speed (a blow-off valve closing)",
             "damping that falls off at high speed: a relief or blow-off valve opening"),
        Term("v+", "m/s", lambda c: _pos(c["velocity_m_s"]),
             "damping in compression only: a check valve, a direction-dependent orifice or a lip seal's one-way drag",
             "damping in rebound only: a rebound check valve, a direction-dependent orifice or a lip seal's one-way drag"),
        Term("s", "m", lambda c: c["stroke_m"],
             "a spring force growing with the stroke: a stiffness in parallel with the liquid spring (a gas spring or elastic stop)",
             "a softer spring than the model: the liquid spring is less stiff than its bulk-modulus law"),
        Term("s^2", "m^2", lambda c: c["stroke_m"] ** 2,
             "a spring force growing with the square of the stroke: a progressive spring the bulk-modulus law lacks",
             "a spring that softens with the square of the stroke"),
        Term("s^3", "m^3", lambda c: c["stroke_m"] ** 3,
             "a stiffening that grows with the cube of the stroke: a stiffer liquid law than the bulk-modulus model",
             "a softening that grows with the cube of the stroke: a softer liquid law than the bulk-modulus model"),
        Term("s*v", "m^2/s", lambda c: c["stroke_m"] * c["velocity_m_s"],
             "damping that grows with the stroke: a metering pin or a stroke-dependent orifice",
             "damping that falls with the stroke: an orifice opening as the damper closes"),
    ),
)

_ORIFICE_LAW = Place(
    "orifice_law", "the orifice's pressure-flow law", "damper", "input", ("orifice_linear_resistance_Pa_s_m3",), "dp", "Pa",
    {"Q": "flow_m3_s", "s": "stroke_m"},
    (
        Term("Q", "m^3/s", lambda c: c["flow_m3_s"],
             "a pressure loss in proportion to the flow: a laminar passage in series with the orifice",
             "less laminar loss than the orifice law has: the oil is thinner than modelled"),
        Term("Q*|Q|", "m^6/s^2", lambda c: c["flow_m3_s"] * jnp.abs(c["flow_m3_s"]),
             "a pressure loss growing as Q|Q|: a smaller orifice area or discharge coefficient than modelled",
             "less turbulent loss than modelled: a larger orifice area or discharge coefficient"),
        Term("Q^3", "m^9/s^3", lambda c: c["flow_m3_s"] ** 3,
             "a loss growing faster than Q^2 at high flow: choking or cavitation at the orifice exit",
             "a loss growing slower than Q^2 at high flow: a discharge coefficient rising with the flow (the jet attaching)"),
        Term("s*Q", "m^4/s", lambda c: c["stroke_m"] * c["flow_m3_s"],
             "a loss that grows with the stroke: a metering pin closing the orifice",
             "a loss that falls with the stroke: an orifice opening along the stroke"),
    ),
)


_CHAMBER_LAW = Place(
    "chamber_law", "the chambers' pressure-volume law", "damper", "input",
    ("chamber_compliance1_m3_Pa", "chamber_compliance2_m3_Pa"), "dC/C", "1", {"p": "p1_Pa, p2_Pa"},
    (
        Term("1", "1", lambda p: jnp.ones_like(p),
             "a softer chamber than the liquid law: extra compliance (air, a flexible wall or seal) at every pressure",
             "a stiffer chamber than the liquid law: the liquid's bulk modulus is higher than modelled"),
        Term("p", "1", lambda p: p / P_REF_PA,
             "a compliance growing with pressure: a wall or hose that swells more as the pressure rises",
             "a stiffening with pressure beyond the bulk-modulus law: the liquid's modulus rises faster than modelled"),
        Term("p0/p", "1", lambda p: P0_PA / jnp.maximum(p, 1.0e3),
             "a compliance falling as 1/p: free gas in the chamber (a gas pocket compresses as an ideal gas)",
             "less gas compliance at low pressure than modelled: the free air is less than modelled"),
    ),
)

def _gauge(ctx, i):
    return ctx[f"p{i}_Pa"] - ctx["atmospheric_pressure_Pa"]


_SEAL_FRICTION = Place(
    "seal_friction", "the seal's friction", "damper", "force", ("damper_force_N", "friction_force_N"), "F", "N",
    {"v": "velocity_m_s", "p1": "p1_Pa - Patm (chamber 1, the piston seal's)", "p2": "p2_Pa - Patm (chamber 2, the rod seal's)"},
    (
        Term("sign(v)", "1", lambda c: _sgn(c["velocity_m_s"]),
             "a friction force of constant size opposing the motion: Coulomb friction (a bearing or gland) beyond the seal model",
             "less Coulomb friction than the seal model has"),
        Term("p1*sign(v)", "Pa", lambda c: _gauge(c, 1) * _sgn(c["velocity_m_s"]),
             "friction growing with chamber 1's pressure: a pressure-energised piston seal",
             "friction falling as chamber 1's pressure rises"),
        Term("p2*sign(v)", "Pa", lambda c: _gauge(c, 2) * _sgn(c["velocity_m_s"]),
             "friction growing with chamber 2's pressure: a pressure-energised rod seal",
             "friction falling as chamber 2's pressure rises"),
    ),
)

_BODY_BALANCE = Place(
    "body_balance", "the body's force balance", "landing", "force", ("body_force_N",), "F", "N",
    {"vc": "body_v_m_s", "s": "main_shortening_m"},
    (
        Term("vc*|vc|", "m^2/s^2", lambda c: c["body_v_m_s"] * jnp.abs(c["body_v_m_s"]),
             "a force on the body growing as v|v| along its motion",
             "a force on the body growing as v|v| against its motion: aerodynamic or rig drag"),
        Term("vc", "m/s", lambda c: c["body_v_m_s"],
             "a force on the body in proportion to its velocity, along its motion",
             "a force on the body in proportion to its velocity, against its motion: viscous drag of the drop rig's guides"),
        Term("sign(vc)", "1", lambda c: _sgn(c["body_v_m_s"]),
             "a constant force along the body's motion",
             "a constant force opposing the body's motion: friction of the drop rig's guide rails"),
        Term("1", "1", lambda c: jnp.ones_like(c["body_v_m_s"]),
             "a constant upward force on the body: a lighter vehicle than modelled, or a lift",
             "a constant downward force on the body: a heavier vehicle than modelled"),
        Term("s", "m", lambda c: c["main_shortening_m"],
             "an upward force on the body growing with the strut's shortening: a load path in parallel with the leg",
             "a downward force on the body growing with the strut's shortening"),
    ),
    free_fall=True,
)

_GROUND_CONTACT = Place(
    "ground_contact", "the footpad's contact with the ground", "landing", "force", ("ground_normal_N",), "F", "N",
    {"d": "penetration_m", "dd": "penetration_rate_m_s"},
    (
        Term("d+", "m", lambda c: _contact(c["penetration_m"]),
             "a stiffer footpad or ground than modelled (a linear spring in contact)",
             "a softer footpad or ground than modelled (a linear spring in contact)"),
        Term("d+^2", "m^2", lambda c: _contact(c["penetration_m"]) ** 2,
             "a contact stiffening with penetration: a progressive footpad or a compacting soil",
             "a contact softening with penetration: a crushable footpad"),
        Term("H(d)*dd", "m/s", lambda c: _in_contact(c["penetration_m"]) * c["penetration_rate_m_s"],
             "more contact damping than eq (36) has, at every penetration: a lossier footpad or soil than modelled",
             "less contact damping than eq (36) has: a livelier footpad or ground than modelled"),
        Term("d+*dd", "m^2/s", lambda c: _contact(c["penetration_m"]) * c["penetration_rate_m_s"],
             "contact damping growing with penetration (Hunt-Crossley): a lossy footpad or soil",
             "less contact damping than modelled"),
    ),
)

_TRANSDUCERS = Place(
    "transducers", "what the transducers read", "sensors", "observe", ("main_force_N", "stroke_m"), "reading", "N or m",
    {"F": "main_force_N", "a": "accel_m_s2"},
    (
        Term("F*|F|", "N^2", lambda c: c["main_force_N"] * jnp.abs(c["main_force_N"]),
             "a load cell whose gain grows with load: a nonlinear force transducer", "a load cell whose gain falls with load",
             channel="main_force_N"),
        Term("a", "m/s^2", lambda c: c["accel_m_s2"],
             "a force reading that follows the body's acceleration: the mass between the load cell and the strut",
             "a force reading against the body's acceleration: the load cell sits on an accelerating mass", channel="main_force_N"),
        Term("F", "N", lambda c: c["main_force_N"],
             "a stroke reading that grows with the force: a compliant mount of the stroke transducer",
             "a stroke reading that shrinks with the force: the transducer's mount moves against the stroke", channel="stroke_m"),
    ),
)

PLACES: dict[str, Place] = {p.name: p for p in (_DAMPER_FORCE, _ORIFICE_LAW, _CHAMBER_LAW, _SEAL_FRICTION, _BODY_BALANCE,
                                                _GROUND_CONTACT, _TRANSDUCERS)}


def _check(place: str, terms) -> Place:
    if place not in PLACES:
        raise KeyError(f"unknown place {place!r}; the places are {list(PLACES)}")
    p = PLACES[place]
    for t in terms:
        p.term(t)
    return p


class DiscoveredTerm(Effect):
    """``sum_j coefficients[j] * phi_j`` at one :class:`Place` of the damper or the landing (addition).

    ``place`` and ``terms`` (the library term names, in order) are static structure;
    ``coefficients`` (one per term, physical units: the place's unit over the term's) are traced,
    so a diagnosis linearises and fits them.  At the chamber law the sum is a fraction of each
    chamber's liquid compliance ``V_i / B`` added to its compliance (eq 10), each chamber from its
    own pressure; at the orifice law it is a pressure loss, entered as a resistance on the flow
    (``dp / Q``, written as the loss's terms divided by ``Q``); elsewhere it is a force added to
    the place's port.  No ODE states.
    """

    equations = "addition"

    place: str = eqx.field(static=True)
    terms: tuple[str, ...] = eqx.field(static=True)
    coefficients: jnp.ndarray

    def __init__(self, place: str, terms, coefficients=None):
        terms = tuple(terms)
        _check(place, terms)
        if PLACES[place].where == "sensors":
            raise ValueError("the transducers' place is an observation model: use DiscoveredSensorTerm")
        self.place, self.terms = place, terms
        c = jnp.zeros(len(terms)) if coefficients is None else jnp.asarray(coefficients, dtype=jnp.float64)
        if c.shape != (len(terms),):
            raise ValueError(f"discovered term at {place}: {len(terms)} term(s) {terms} but coefficients of shape {c.shape}")
        self.coefficients = c

    @property
    def name(self) -> str:  # per instance: terms at several places can sit in one model
        return f"discovered_{self.place}"

    @property
    def ports(self) -> tuple[str, ...]:
        return PLACES[self.place].ports

    def _sum(self, ctx):
        p = PLACES[self.place]
        return sum(self.coefficients[j] * p.term(t).fn(ctx) for j, t in enumerate(self.terms)) if self.terms else 0.0

    def __call__(self, ctx, state, params):
        p = PLACES[self.place]
        if p.stage != "force":
            return {}, state
        f = self._sum(dict(ctx, atmospheric_pressure_Pa=params.constants.atmospheric_pressure_Pa))  # gauge pressures
        return {port: f for port in p.ports}, state

    def modify(self, ctx, state, params):
        p = PLACES[self.place]
        if p.stage != "input":
            return {}
        if self.place == "orifice_law":
            # the loss's terms are odd in Q: dividing each by Q gives the resistance the orifice port takes
            q = ctx["flow_m3_s"]
            per_q = {"Q": lambda: 1.0, "Q*|Q|": lambda: jnp.abs(q), "Q^3": lambda: q * q, "s*Q": lambda: ctx["stroke_m"]}
            r = sum(self.coefficients[j] * per_q[t]() for j, t in enumerate(self.terms)) if self.terms else 0.0
            return {"orifice_linear_resistance_Pa_s_m3": r}
        if self.place == "chamber_law":
            b = params.damper.liquid_bulk_modulus_Pa
            out = {}
            for i in (1, 2):
                pr = ctx[f"p{i}_Pa"]
                frac = sum(self.coefficients[j] * p.term(t).fn(pr) for j, t in enumerate(self.terms)) if self.terms else 0.0
                out[f"chamber_compliance{i}_m3_Pa"] = frac * ctx[f"v{i}_m3"] / b
            return out
        return {}


class DiscoveredSensorTerm(eqx.Module):
    """The transducers' place: ``sum_j c_j phi_j(recorded channels)`` added to each term's channel (addition).

    An observation model like :class:`lsdjax.physics.transducer.TransducerDynamics` (``observe``);
    the force terms read the body's acceleration and the strut's force, the stroke term the strut's force."""

    terms: tuple[str, ...] = eqx.field(static=True)
    coefficients: jnp.ndarray
    place: str = eqx.field(static=True, default="transducers")

    def __init__(self, terms, coefficients=None):
        terms = tuple(terms)
        _check("transducers", terms)
        self.terms = terms
        self.place = "transducers"
        c = jnp.zeros(len(terms)) if coefficients is None else jnp.asarray(coefficients, dtype=jnp.float64)
        if c.shape != (len(terms),):
            raise ValueError(f"discovered sensor term: {len(terms)} term(s) {terms} but coefficients of shape {c.shape}")
        self.coefficients = c

    def observe(self, t_s, outputs: dict) -> dict:
        pl = PLACES["transducers"]
        out = dict(outputs)
        for j, name in enumerate(self.terms):
            t = pl.term(name)
            missing = [k for k in (t.channel, "main_force_N", "accel_m_s2") if k not in outputs]
            if missing:
                raise KeyError(f"discovered sensor term {name!r}: channel(s) {missing} not among the outputs {sorted(outputs)}")
            out[t.channel] = out[t.channel] + self.coefficients[j] * t.fn(outputs)
        return out


def discovered_effect(place: str, terms, coefficients=None):
    """The effect for ``place`` (:class:`DiscoveredSensorTerm` at the transducers, else :class:`DiscoveredTerm`)."""
    if place == "transducers":
        return DiscoveredSensorTerm(terms, coefficients)
    return DiscoveredTerm(place, terms, coefficients)
