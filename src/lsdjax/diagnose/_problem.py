"""The diagnosis's least-squares problem: the 3-DOF model of every leg and drop against the recordings.

Follow the data: :func:`drop_records` stacks the drops of a :class:`lsdjax.data.Dataset`
(conditions x legs x samples per channel) with a noise level per channel estimated from
the recording itself (:func:`lsdjax.diagnose._locate.noise_rms`).  :class:`Layout` places
the parameters of a set of catalogue candidates in one vector; a *member* of a batched fit is
one candidate (or the baseline, or a pair) and frees only its own entries of that vector, so
every candidate is fitted by the same compiled program (``jax.vmap`` over members).

Residuals are the whitened ``(gain * model + offset - measured)`` per sample, the transducer
nuisances profiled out (:mod:`lsdjax.nuisance`) and the noise of each channel modelled from its
free fall (:func:`lsdjax.data.estimate_noise`), so the cost is a chi-square under that noise
model.  Every member also frees one scale factor on all legs'
discharge coefficients (the drops' most sensitive damper parameter, whose estimate from the
local damper stage carries a filter bias of ~2 %): without it, a candidate could win by
absorbing that bias.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Optional, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..catalogue import CATALOGUE, build_variant
from ..data import MAX_ORDER, ChannelNoise, estimate_noise, free_fall_mask, noise_rms
from .. import optimize as O
from ..nuisance import Nuisances, profile
from ..fit import FitError
from ..optimize import stack
from ..simulation import CHANNELS, drop_channels
from ..solver import adjoint as solver_adjoint, succeeded
from ._carry import delta_u, from_natural, qs_residual, to_natural

LEG_CHANNELS = ("stroke_m", "main_force_N", "aux_force_N")
CD_SCALE_BOUNDS = (0.8, 1.25)
LEG_CD_BOUNDS = (0.9, 1.1)  # a leg's Cd relative to the first leg's, after the local damper stage's estimates


@dataclasses.dataclass
class DropRecords:
    """Drops stacked as arrays: ``measured[ch]`` is ``(conditions, legs, n)`` for the leg channels and
    ``(conditions, n)`` for the body acceleration; ``sigma`` the matching noise rms (the noise
    model's innovation rms); ``filters`` the matching whitening filters ``(..., taps)`` divided by
    ``sigma``; ``noise`` the :class:`lsdjax.data.ChannelNoise` of each ``(channel, leg)`` (leg None
    for the body acceleration); ``weight`` 0 where missing; ``nuisances`` what is profiled."""

    conditions: list
    heights_m: np.ndarray
    legs: list
    time_s: np.ndarray
    measured: dict
    sigma: dict
    weight: dict
    filters: dict
    noise: dict
    nuisances: Nuisances

    def subset(self, conditions: Sequence[int]) -> "DropRecords":
        idx = [self.conditions.index(c) for c in conditions]
        pick = lambda d: {k: v[idx] for k, v in d.items()}  # noqa: E731
        return DropRecords([self.conditions[i] for i in idx], self.heights_m[idx], self.legs, self.time_s,
                           pick(self.measured), pick(self.sigma), pick(self.weight), pick(self.filters), self.noise,
                           self.nuisances)

    def one_leg(self, leg: int) -> "DropRecords":
        """The records of damper ``leg`` alone: every other damper's series and the body acceleration (its
        model is the mean of every leg's; one leg cannot stand for it) weighted 0.  The arrays keep their
        shapes, so the programs compiled for these records serve a fit to one leg too."""
        j = self.legs.index(leg)
        weight = {}
        for ch, w in self.weight.items():
            weight[ch] = np.zeros_like(w)
            if ch != "accel_m_s2":
                weight[ch][:, j] = w[:, j]
        return dataclasses.replace(self, weight=weight)

    @property
    def n_residuals(self) -> int:
        return int(sum(self.n_channel.values()))

    @property
    def n_channel(self) -> dict:
        """Residual samples per channel (the recorded series times their length)."""
        return {ch: int(np.sum(w > 0)) * len(self.time_s) for ch, w in self.weight.items()}


def drop_records(dataset, legs: Sequence[int], nuisances: Nuisances = Nuisances(), noise_model: str = "free fall") -> DropRecords:
    """Stack the dataset's drops; every drop must share one time base (as the bundled campaigns do).

    ``noise_model``: ``"free fall"`` (default) models each channel's noise from the free fall of
    every drop (:func:`lsdjax.data.estimate_noise`; one model per transducer, pooled over the
    drops); ``"white"`` takes the white level of each record (second difference, the earlier
    behaviour).  ``nuisances``: the transducer offsets and gains the residuals profile out."""
    if noise_model not in ("free fall", "white"):
        raise ValueError(f"noise_model {noise_model!r}: expected 'free fall' or 'white'")
    drops = sorted(dataset.drops(), key=lambda t: t.condition)
    if not drops:
        raise FitError("diagnosis: the dataset has no drop tests; the 3-DOF model has nothing to be compared with")
    t0 = np.asarray(drops[0].time_s)
    for t in drops[1:]:
        if len(t.time_s) != len(t0) or not np.allclose(t.time_s, t0, atol=1e-9):
            raise FitError(f"diagnosis: drop {t.id} has another time base than {drops[0].test_id}; resample them to one")
    n, c, l = len(t0), len(drops), len(legs)
    quiet = [free_fall_mask(t.time_s, [t.stroke_m[leg] for leg in legs if leg in t.stroke_m]) for t in drops]

    def model_of(series):
        """Noise model of one transducer from its records ``series`` (one per drop, None where absent)."""
        present = [(x, q) for x, q in zip(series, quiet) if x is not None]
        if noise_model == "white":
            sig = max(noise_rms(np.concatenate([x for x, _ in present])), 1e-12)
            return ChannelNoise(sigma=sig, ar=(1.0,), total_rms=sig, n_quiet=0, source="second difference")
        return estimate_noise([x[q] for x, q in present], fallback=np.concatenate([x for x, _ in present]))

    meas, sig, w, filt, noise = {}, {}, {}, {}, {}
    for ch in LEG_CHANNELS:
        m = np.zeros((c, l, n))
        s = np.ones((c, l))
        ww = np.zeros((c, l))
        f = np.zeros((c, l, MAX_ORDER + 1))
        f[..., 0] = 1.0
        for j, leg in enumerate(legs):
            series = [getattr(t, ch).get(leg) for t in drops]
            if all(x is None for x in series):
                continue
            nm = noise[(ch, leg)] = model_of(series)
            for i, x in enumerate(series):
                if x is not None:
                    m[i, j], s[i, j], ww[i, j], f[i, j] = x, max(nm.sigma, 1e-12), 1.0, nm.filter()
        meas[ch], sig[ch], w[ch], filt[ch] = m, s, ww, f
    m = np.zeros((c, n))
    s = np.ones(c)
    ww = np.zeros(c)
    f = np.zeros((c, MAX_ORDER + 1))
    f[:, 0] = 1.0
    series = [t.accel_m_s2 for t in drops]
    if any(x is not None for x in series):
        nm = noise[("accel_m_s2", None)] = model_of(series)
        for i, x in enumerate(series):
            if x is not None:
                m[i], s[i], ww[i], f[i] = x, max(nm.sigma, 1e-12), 1.0, nm.filter()
    meas["accel_m_s2"], sig["accel_m_s2"], w["accel_m_s2"], filt["accel_m_s2"] = m, s, ww, f
    # every campaign keeps MAX_ORDER + 1 taps (zeros beyond its longest model), so the compiled
    # residuals of white and coloured records are one program
    return DropRecords([t.condition for t in drops], np.asarray([t.drop_height_m for t in drops]), list(legs), t0, meas, sig, w,
                       filt, noise, nuisances)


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

    def restricted(self, members: Sequence[tuple], leg_cd: Optional[int] = None) -> "Layout":
        """This layout cut to the candidates ``members`` free (tuples of names), in this layout's order, with its legs'
        Cd factors (or ``leg_cd``): a fit of a few members in it integrates and differentiates a smaller model
        than the whole catalogue's.  Values move between layouts by name (:meth:`starts_of`).  A carried
        candidate no member frees is left out with its quasi-static residual, a constant of every member's
        chi-square: compare chi-squares of fits in one layout."""
        used = {c for m in members for c in m}
        if used - set(self.candidates):
            raise ValueError(f"members free {sorted(used - set(self.candidates))}, which the layout does not hold")
        return Layout.of([c for c in self.candidates if c in used], leg_cd=self.leg_cd if leg_cd is None else leg_cd,
                         carry=self.carry)

    def width_of(self, members: Sequence[tuple]) -> int:
        """The batch width ``members`` need in this layout: the Cd scale, the most parameters one of them
        frees, the legs' Cd factors."""
        return 1 + max(sum(len(CATALOGUE[c].fit) for c in m) for m in members) + self.leg_cd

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
    filters: dict  # channel -> whitening filters divided by sigma (DropRecords.filters)
    carry: dict  # candidate -> ._carry.CarryArrays: the quasi-static tests carried along
    nuisances: Nuisances = eqx.field(static=True, default=Nuisances())


def make_data(records: DropRecords, params_by_leg: dict, carries: Sequence = ()) -> Data:
    """The records and the legs' parameters as arrays; ``carries``: the :class:`._carry.Carry` of
    the candidates that carry the quasi-static tests along (their legs must be the records')."""
    for c in carries:
        if tuple(c.legs) != tuple(records.legs):
            raise ValueError(f"{c.candidate}: its quasi-static carry is for dampers {c.legs}, the records' are {records.legs}")
    j = lambda d: {k: jnp.asarray(v) for k, v in d.items()}
    return Data(stack([params_by_leg[l] for l in records.legs]), jnp.asarray(records.heights_m),
                jnp.asarray(records.legs, dtype=jnp.float64), jnp.asarray(records.time_s), j(records.measured),
                j(records.sigma), j(records.weight), j(records.filters), {c.candidate: c.arrays() for c in carries},
                records.nuisances)


def full_theta(layout: Layout, u, member: Member):
    theta = jnp.concatenate([jnp.asarray(layout.neutral()), jnp.zeros(1)])
    return theta.at[member.idx].set(to_physical(u, member.lo, member.hi, member.log))[:-1]


STATE_KEYS = ("velocity_m_s", "p1_Pa", "yf_m")  # model states the mismatch is binned against


# jitted with the layout static: traced once per layout, shapes and options in a process, however many
# programs call it (a step's Jacobian and its damping trials, the covariances), which JAX then transforms
@functools.partial(jax.jit, static_argnames=("layout", "mode", "keys"))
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


def residual_parts(model: dict, rec, xp=jnp) -> dict:
    """The whitened residuals per channel, the transducer nuisances profiled out.

    The one definition of the misfit (the fits, the scores, the standard errors and the stage beyond
    the catalogue all use it): for each channel, :func:`lsdjax.nuisance.profile` of the model against
    ``rec.measured`` under ``rec.filters`` and ``rec.weight``, with the offsets and gains
    ``rec.nuisances`` names (``rec``: :class:`DropRecords` or :class:`Data`).  Leg channels are
    ``(conditions, legs, n)``; the body acceleration is ``(conditions, n)``, its model the mean of
    the legs' quarter-vehicle models.  ``xp`` is ``jax.numpy`` (traced) or ``numpy`` (on the host).
    """
    return {ch: _profiled(model, rec, ch, xp)[0] for ch in CHANNEL_ORDER}


CHANNEL_ORDER = LEG_CHANNELS + ("accel_m_s2",)


def _profiled(model: dict, rec, ch: str, xp):
    m = xp.mean(model["accel_m_s2"], axis=1) if ch == "accel_m_s2" else model[ch]
    nu = rec.nuisances
    return profile(m, rec.measured[ch], rec.filters[ch], rec.weight[ch], offset=nu.offsets, gain=nu.gain_on(ch), xp=xp)


def seen_channels(model: dict, rec) -> dict:
    """What the transducers would read of ``model`` (host side): ``gain * model + offset`` per channel,
    the nuisances profiled against ``rec`` (a :class:`DropRecords`); the acceleration ``(conditions, n)``."""
    out = {}
    for ch in CHANNEL_ORDER:
        _, g, o = _profiled(model, rec, ch, np)
        m = np.mean(model["accel_m_s2"], axis=1) if ch == "accel_m_s2" else np.asarray(model[ch])
        out[ch] = g[..., None] * m + o[..., None]
    return out


def nuisance_table(model: dict, records: DropRecords) -> dict:
    """The profiled gains and offsets with their standard errors, per channel
    (:func:`lsdjax.nuisance.nuisance_estimates`), for the report and diagnosis.toml."""
    from ..nuisance import nuisance_estimates

    out = {}
    nu = records.nuisances
    for ch in CHANNEL_ORDER:
        m = np.mean(model["accel_m_s2"], axis=1) if ch == "accel_m_s2" else model[ch]
        out[ch] = nuisance_estimates(m, records.measured[ch], records.filters[ch], records.weight[ch], offset=nu.offsets,
                                     gain=nu.gain_on(ch))
    return out


def residual(layout: Layout, u, member: Member, data: Data):
    """Noise-normalised residuals of one member over every channel, leg and condition (NaN on solver failure),
    and one per candidate that carries the quasi-static tests (the same for every member that does
    not free it: a constant)."""
    theta = full_theta(layout, u, member)
    out, result = model_channels(layout, theta, data)
    r = [x.reshape(-1) for x in residual_parts(out, data).values()]
    # the quasi-static tests carried along: one residual per carried candidate (._carry.Carry.qs_residual)
    r += [qs_residual(data.carry[c.candidate], theta[layout.index(c.candidate, c.parameter)])[None] for c in layout.carry]
    r = jnp.concatenate(r)
    ok = jnp.all(succeeded(result))
    return jnp.where(ok, r, jnp.nan)


def nuisance_rows(model: dict, records: DropRecords, test_ids: dict, errors: Optional[dict] = None) -> list[dict]:
    """:func:`nuisance_table` as rows for the report and diagnosis.toml: one per recorded series
    (``test``, ``channel``, ``leg``, ``offset``, ``offset_se``) and one per gain-profiled transducer
    (``test = "all"``, ``gain``, ``gain_se``); ``leg`` 0 for the body acceleration.  ``errors``: channel ->
    ``{"gain_se", "offset_se"}`` to report instead of the conditional ones (the marginal errors of
    :func:`._select.nuisance_errors`)."""
    rows = []
    for ch, est in nuisance_table(model, records).items():
        est = {**est, **(errors or {}).get(ch, {})}
        w = records.weight[ch]
        if ch == "accel_m_s2":
            w, off, ose = w[:, None], est["offset"][:, None], est["offset_se"][:, None]
            legs, g, gse = [0], est["gain"][:, None], est["gain_se"][:, None]
        else:
            off, ose, legs, g, gse = est["offset"], est["offset_se"], records.legs, est["gain"], est["gain_se"]
        for j, leg in enumerate(legs):
            if records.nuisances.offsets:
                for i, c in enumerate(records.conditions):
                    if w[i, j] > 0:
                        rows.append({"test": test_ids.get(c, f"c{c}"), "channel": ch, "leg": int(leg),
                                     "offset": float(off[i, j]), "offset_se": float(ose[i, j])})
            if records.nuisances.gain_on(ch) and np.any(w[:, j] > 0):
                rows.append({"test": "all", "channel": ch, "leg": int(leg), "gain": float(g[0, j]), "gain_se": float(gse[0, j])})
    return rows
