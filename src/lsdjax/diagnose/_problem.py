"""The diagnosis's least-squares problem: the 3-DOF model of every leg and drop against the recordings.

Follow the data: :func:`drop_records` stacks the drops of a :class:`lsdjax.data.Dataset`
(conditions x legs x samples per channel) with a noise level per channel estimated from
the recording itself (:func:`lsdjax.diagnose._locate.noise_rms`).  :class:`Layout` places
the parameters of a set of catalogue candidates in one vector; a *member* of a batched fit is
one candidate (or the baseline, or a pair) and frees only its own entries of that vector, so
every candidate is fitted by the same compiled program (``jax.vmap`` over members).

Residuals are ``(model - measured) / sigma`` per sample, so the cost is a chi-square under
the estimated white-noise model.  Every member also frees one scale factor on all legs'
discharge coefficients (the drops' most sensitive damper parameter, whose estimate from the
local damper stage carries a filter bias of ~2 %): without it, a candidate could win by
absorbing that bias.
"""

from __future__ import annotations

import dataclasses
from typing import Optional, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..catalogue import CATALOGUE, build_variant
from .. import optimize as O
from ..fit import FitError
from ..optimize import stack
from ..simulation import CHANNELS, drop_channels
from ..solver import adjoint as solver_adjoint, succeeded
from ._carry import delta_u, from_natural, qs_residual, to_natural
from ._locate import noise_rms

LEG_CHANNELS = ("stroke_m", "main_force_N", "aux_force_N")
CD_SCALE_BOUNDS = (0.8, 1.25)
LEG_CD_BOUNDS = (0.9, 1.1)  # a leg's Cd relative to the first leg's, after the local damper stage's estimates


@dataclasses.dataclass
class DropRecords:
    """Drops stacked as arrays: ``measured[ch]`` is ``(conditions, legs, n)`` for the leg channels and
    ``(conditions, n)`` for the body acceleration; ``sigma`` the matching noise rms; ``weight`` 0 where missing."""

    conditions: list
    heights_m: np.ndarray
    legs: list
    time_s: np.ndarray
    measured: dict
    sigma: dict
    weight: dict

    def subset(self, conditions: Sequence[int]) -> "DropRecords":
        idx = [self.conditions.index(c) for c in conditions]
        return DropRecords([self.conditions[i] for i in idx], self.heights_m[idx], self.legs, self.time_s,
                           {k: v[idx] for k, v in self.measured.items()}, {k: v[idx] for k, v in self.sigma.items()},
                           {k: v[idx] for k, v in self.weight.items()})

    @property
    def n_residuals(self) -> int:
        return int(sum(np.sum(w > 0) * len(self.time_s) for w in self.weight.values()))


def drop_records(dataset, legs: Sequence[int]) -> DropRecords:
    """Stack the dataset's drops; every drop must share one time base (as the bundled campaigns do)."""
    drops = sorted(dataset.drops(), key=lambda t: t.condition)
    if not drops:
        raise FitError("diagnosis: the dataset has no drop tests; the 3-DOF model has nothing to be compared with")
    t0 = np.asarray(drops[0].time_s)
    for t in drops[1:]:
        if len(t.time_s) != len(t0) or not np.allclose(t.time_s, t0, atol=1e-9):
            raise FitError(f"diagnosis: drop {t.id} has another time base than {drops[0].test_id}; resample them to one")
    n, c, l = len(t0), len(drops), len(legs)
    meas, sig, w = {}, {}, {}
    for ch in LEG_CHANNELS:
        m = np.zeros((c, l, n))
        s = np.ones((c, l))
        ww = np.zeros((c, l))
        for i, t in enumerate(drops):
            rec = getattr(t, ch)
            for j, leg in enumerate(legs):
                if leg in rec:
                    m[i, j] = rec[leg]
                    s[i, j] = max(noise_rms(rec[leg]), 1e-12)
                    ww[i, j] = 1.0
        meas[ch], sig[ch], w[ch] = m, s, ww
    m = np.zeros((c, n))
    s = np.ones(c)
    ww = np.zeros(c)
    for i, t in enumerate(drops):
        if t.accel_m_s2 is not None:
            m[i], s[i], ww[i] = t.accel_m_s2, max(noise_rms(t.accel_m_s2), 1e-12), 1.0
    meas["accel_m_s2"], sig["accel_m_s2"], w["accel_m_s2"] = m, s, ww
    return DropRecords([t.condition for t in drops], np.asarray([t.drop_height_m for t in drops]), list(legs), t0, meas, sig, w)


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where each (candidate, parameter) sits in the full parameter vector; entry 0 is the Cd scale.

    ``leg_cd`` (0 by default): the number of legs after the first whose discharge coefficient
    gets a factor of its own, relative to the first leg's (which the common scale sets); they
    sit after the candidates' entries and every member of such a layout frees them (the
    polishing fit of a diagnosis's winner, :func:`lsdjax.diagnose._run.diagnose`).
    ``carry``: the candidates the quasi-static tests see, whose parameter moves the legs'
    quasi-static parameters (:mod:`._carry`; applied by :func:`carried`): their structure only
    (:class:`._carry.CarrySpec`); the numbers are data (:class:`Data`'s ``carry``), so one
    compiled program serves every campaign.
    """

    candidates: tuple
    entries: tuple  # ((candidate, parameter), ...) after the Cd scale
    leg_cd: int = 0
    carry: tuple = ()  # ._carry.CarrySpec of the candidates that carry the quasi-static tests along

    @classmethod
    def of(cls, names: Sequence[str], leg_cd: int = 0, carry: Sequence = ()) -> "Layout":
        """``carry``: :class:`._carry.Carry` (or their specs); only those of candidates in ``names`` are kept."""
        entries = tuple((n, p) for n in names for p in CATALOGUE[n].fit)
        specs = tuple(getattr(c, "spec", c) for c in carry)
        return cls(tuple(names), entries, int(leg_cd), tuple(c for c in specs if c.candidate in names))

    def index(self, name: str, parameter: str) -> int:
        """Where candidate ``name``'s ``parameter`` sits in the full vector."""
        return 1 + self.entries.index((name, parameter))

    def starts_of(self, theta, names: Sequence[str], cd_scale: bool = True) -> dict:
        """Start values (the keys :meth:`member` reads) of the candidates ``names`` at a fit's ``theta``,
        and its Cd scale unless ``cd_scale`` is false: one fit's optimum starting another."""
        out = {"cd_scale": float(theta[0])} if cd_scale else {}
        out.update({f"{n}.{p}": float(theta[self.index(n, p)]) for n in names for p in CATALOGUE[n].fit})
        return out

    @property
    def size(self) -> int:
        return 1 + len(self.entries) + self.leg_cd

    @property
    def leg_cd_index(self) -> int:
        """Index of the second leg's Cd factor in the full vector (the others follow)."""
        return 1 + len(self.entries)

    def neutral(self) -> np.ndarray:
        return np.asarray([1.0] + [CATALOGUE[n].neutral(p) for n, p in self.entries] + [1.0] * self.leg_cd)

    def bounds(self, i: int):
        if i == 0:
            return (*CD_SCALE_BOUNDS, True)
        if i >= self.leg_cd_index:
            return (*LEG_CD_BOUNDS, True)
        n, p = self.entries[i - 1]
        lo, hi = CATALOGUE[n].bounds(p)
        return lo, hi, p in CATALOGUE[n].log

    def values(self, theta) -> dict:
        out = {n: {} for n in self.candidates}
        for i, (n, p) in enumerate(self.entries):
            out[n][p] = theta[i + 1]
        return out

    def member(self, names: Sequence[str], width: int, start: Optional[dict] = None):
        """Index, bounds and start (unconstrained) of a member freeing ``names`` (plus the Cd scale, and the
        legs' Cd factors of a ``leg_cd`` layout: start keys ``cd_leg_factor.K``, K = 2, 3, ... the leg's
        position), padded to ``width``."""
        idx = [0] + [self.index(n, p) for n in names for p in CATALOGUE[n].fit]
        idx += list(range(self.leg_cd_index, self.leg_cd_index + self.leg_cd))
        if len(idx) > width:
            raise ValueError(f"member {names} has {len(idx)} parameters, more than the batch width {width}")
        lo, hi, lg, u0 = [], [], [], []
        for i in idx:
            a, b, is_log = self.bounds(i)
            if i == 0:
                x = (start or {}).get("cd_scale", 1.0)
            elif i >= self.leg_cd_index:
                x = (start or {}).get(f"cd_leg_factor.{i - self.leg_cd_index + 2}", 1.0)
            else:
                n, p = self.entries[i - 1]
                x = (start or {}).get(f"{n}.{p}", CATALOGUE[n].start.get(p, CATALOGUE[n].neutral(p)))
            lo.append(a), hi.append(b), lg.append(is_log), u0.append(to_unconstrained(x, a, b, is_log))
        pad = width - len(idx)
        sink = self.size  # a slot past the end: padded entries change nothing
        return (np.asarray(idx + [sink] * pad), np.asarray(lo + [0.0] * pad), np.asarray(hi + [1.0] * pad),
                np.asarray(lg + [False] * pad), np.asarray(u0 + [0.0] * pad), len(idx))


def to_unconstrained(x, lo, hi, log) -> float:
    """:func:`lsdjax.optimize.to_unconstrained` as a Python float, a start 1e-6 of the range inside a bound."""
    return float(O.to_unconstrained(x, lo, hi, log, margin=1e-6))


to_physical = O.to_physical  # the candidates' bounded coordinates are the optimizer layer's


class Member(eqx.Module):
    idx: jnp.ndarray
    lo: jnp.ndarray
    hi: jnp.ndarray
    log: jnp.ndarray


class Data(eqx.Module):
    params_legs: object  # stacked Parameters, one per leg
    heights_m: jnp.ndarray
    legs: jnp.ndarray
    ts: jnp.ndarray
    measured: dict
    sigma: dict
    weight: dict
    carry: dict  # candidate -> ._carry.CarryArrays: the quasi-static tests carried along


def make_data(records: DropRecords, params_by_leg: dict, carries: Sequence = ()) -> Data:
    """The records and the legs' parameters as arrays; ``carries``: the :class:`._carry.Carry` of
    the candidates that carry the quasi-static tests along (their legs must be the records')."""
    for c in carries:
        if tuple(c.legs) != tuple(records.legs):
            raise ValueError(f"{c.candidate}: its quasi-static carry is for dampers {c.legs}, the records' are {records.legs}")
    j = lambda d: {k: jnp.asarray(v) for k, v in d.items()}
    return Data(stack([params_by_leg[l] for l in records.legs]), jnp.asarray(records.heights_m),
                jnp.asarray(records.legs, dtype=jnp.float64), jnp.asarray(records.time_s), j(records.measured),
                j(records.sigma), j(records.weight), {c.candidate: c.arrays() for c in carries})


def full_theta(layout: Layout, u, member: Member):
    theta = jnp.concatenate([jnp.asarray(layout.neutral()), jnp.zeros(1)])
    return theta.at[member.idx].set(to_physical(u, member.lo, member.hi, member.log))[:-1]


STATE_KEYS = ("velocity_m_s", "p1_Pa", "yf_m")  # model states the mismatch is binned against


def model_channels(layout: Layout, theta, data: Data, mode: str = "forward", keys=CHANNELS):
    """Channels (and any other outputs in ``keys``) of every (condition, leg) for the full parameter
    vector ``theta``; and the solver results."""
    variant = build_variant(layout.values(theta))
    scales = cd_scales(layout, theta, data.legs.shape[0])
    params_legs = carried(layout, theta, data.params_legs, data.carry)
    adjoint = solver_adjoint(mode)

    def leg(p, leg_no, scale, h):
        p = p.replace(discharge_coefficient=p.damper.discharge_coefficient * scale)
        return drop_channels(variant, p, h, leg_no, data.ts, adjoint=adjoint, keys=keys)

    per_cond = lambda h: jax.vmap(lambda p, l, c: leg(p, l, c, h))(params_legs, data.legs, scales)
    return jax.vmap(per_cond)(data.heights_m)


def carried(layout: Layout, theta, params_legs, carry: dict):
    """The legs' stacked parameters with the quasi-static re-identification of the layout's carried
    candidates at ``theta`` (:mod:`._carry`): each quasi-static parameter shifted by the carry's
    interpolated shift (in log for the log-scaled ones); ``carry``: :class:`Data`'s.  Addition (the
    diagnosis's, not the paper's).  A shift of exactly 0 (every member at the candidate's neutral
    value, so every member that does not free it) leaves the value untouched, bit for bit."""
    for c in layout.carry:
        if c.candidate not in carry:
            raise ValueError(f"the layout carries {c.candidate}'s quasi-static tests; the data holds no carry for it")
        du = delta_u(carry[c.candidate], theta[layout.index(c.candidate, c.parameter)])
        for j, q in enumerate(c.names):
            old = getattr(params_legs.damper, q)
            new = from_natural(q, to_natural(q, old, jnp) + du[:, j], jnp)
            params_legs = params_legs.replace(**{q: jnp.where(du[:, j] == 0.0, old, new)})
    return params_legs


def cd_scales(layout: Layout, theta, n_legs: int, xp=jnp):
    """Each leg's factor on its discharge coefficient: the common scale ``theta[0]``, times the
    leg's own factor in a ``leg_cd`` layout (the first leg's is 1)."""
    if not layout.leg_cd:
        return theta[0] * xp.ones(n_legs)
    if layout.leg_cd != n_legs - 1:
        raise ValueError(f"layout frees {layout.leg_cd} legs' Cd factors; the data has {n_legs} legs")
    i = layout.leg_cd_index
    return theta[0] * xp.concatenate([xp.ones(1), theta[i:i + layout.leg_cd]])


def residual_parts(model: dict, measured: dict, sigma: dict, weight: dict, xp=jnp) -> dict:
    """The noise-normalised residuals per channel: ``(model - measured) / sigma * weight``.

    The one definition of the misfit (the fits, the scores, the standard errors and the learned
    term all use it): leg channels are ``(conditions, legs, n)``; the body acceleration is
    ``(conditions, n)``, its model the mean of the legs' quarter-vehicle models.  ``xp`` is
    ``jax.numpy`` (traced) or ``numpy`` (records and model outputs on the host).
    """
    parts = {ch: (model[ch] - measured[ch]) / sigma[ch][..., None] * weight[ch][..., None] for ch in LEG_CHANNELS}
    acc = xp.mean(model["accel_m_s2"], axis=1)
    parts["accel_m_s2"] = (acc - measured["accel_m_s2"]) / sigma["accel_m_s2"][:, None] * weight["accel_m_s2"][:, None]
    return parts


def residual(layout: Layout, u, member: Member, data: Data):
    """Noise-normalised residuals of one member over every channel, leg and condition (NaN on solver failure),
    and one per candidate that carries the quasi-static tests (the same for every member that does
    not free it: a constant)."""
    theta = full_theta(layout, u, member)
    out, result = model_channels(layout, theta, data)
    r = [x.reshape(-1) for x in residual_parts(out, data.measured, data.sigma, data.weight).values()]
    # the quasi-static tests carried along: one residual per carried candidate (._carry.Carry.qs_residual)
    r += [qs_residual(data.carry[c.candidate], theta[layout.index(c.candidate, c.parameter)])[None] for c in layout.carry]
    r = jnp.concatenate(r)
    ok = jnp.all(succeeded(result))
    return jnp.where(ok, r, jnp.nan)
