"""The local damper model's own bias, measured on a simulation of the fitted sets (addition).

The drop stage drives the local damper model with the Savitzky-Golay filtered recorded stroke and
velocity.  The filter rounds the peak velocity and the noise on the stroke adds to the squared
velocity, so even a perfect model gives a biased discharge coefficient (and a biased profiled
main-force gain; benchmarks/RESULTS.md measures both).  The paper's method has this bias too; it
is not a statistical error.

The calibration measures it where the fit landed: each leg is simulated with its fitted set by the
3-DOF model (:class:`lsdjax.Simulation`) at every recorded drop's height, duration and sample rate,
noise of each channel's model is added (seeded): its autoregressive model estimated from the
drops' free falls, pooled over the legs (:func:`channel_noise_models`; white at the record's
second-difference level where they are too short, :func:`lsdjax.data.noise_rms`), so a coloured channel's
share of the bias (hum and coloured noise in the filtered velocity) is reproduced; drift slower
than the free fall is not seen there and is not reproduced.  The drop stage is run on that
simulation exactly as on the recordings.  Its coefficient
against the set it was simulated with, and its gain against 1, are the bias factors; the
recordings' estimates are divided by them (one step of a parametric-bootstrap bias correction),
and the simulation's own standard errors are added to theirs in quadrature.  The bias is the
method's (the same filter, window and noise level for every leg), so where the dampers' factors
agree within their errors (a chi-square test at 1 %) their weighted mean is used for all of them:
one simulated noise draw per leg would otherwise add its own scatter to each leg's value.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..data import Dataset, DropTest, estimate_noise, free_fall_mask, noise_rms
from ..params import DamperParams, Parameters
from ..simulation import Simulation
from ..systems import DamperModel

__all__ = ["LocalModelBias", "calibrated", "local_model_bias", "simulated_drops"]

CHANNELS = ("stroke_m", "main_force_N", "aux_force_N")


@dataclasses.dataclass(frozen=True)
class LocalModelBias:
    """Per damper: the drop stage's discharge coefficient on the simulation over the one simulated
    (``cd_factor``) and its profiled main-force gain (``gain_factor``, 1 without gains), each with
    its standard error as a fraction; ``seed`` of the simulated noise."""

    cd_factor: dict
    cd_factor_se: dict
    gain_factor: dict
    gain_factor_se: dict
    seed: int
    pooled: bool = False  # the factors are the dampers' weighted mean (they agreed within their errors)


def simulated_drops(dataset: Dataset, sets: dict, base: Parameters, *, seed: int = 0,
                    model: DamperModel = DamperModel(), noise: str = "recorded") -> Dataset:
    """A copy of ``dataset`` whose drops are the 3-DOF model's landings of each leg with its set
    ``sets[leg]`` (a symmetric landing per leg, as :mod:`lsdjax.synth` makes a campaign), sampled on
    the record's own times, with noise of each channel's recorded model (seeded by ``seed``).
    Quasi-static tests, the body acceleration (the drop stage does not read it) and channels a record
    lacks are left as they are (absent stays absent).  ``noise``: ``"recorded"`` (each channel's model,
    module docstring) or ``"white"`` (each series' second-difference level)."""
    if noise not in ("recorded", "white"):
        raise ValueError(f"simulated_drops: noise {noise!r}: expected 'recorded' or 'white'")
    rng = np.random.Generator(np.random.PCG64(seed))
    sims = {d: Simulation(base.replace(damper=DamperParams(**s)), damper=model, name=f"calibration, damper {d}")
            for d, s in sets.items()}
    models = channel_noise_models(dataset) if noise == "recorded" else {}
    tests = []
    for t in dataset.tests:
        if not isinstance(t, DropTest):
            tests.append(t)
            continue
        time = np.asarray(t.time_s)
        runs = {d: sims[d].drop(t.drop_height_m, t_end_s=float(time[-1]), sample_rate_hz=t.sample_rate_hz)
                for d in sorted(set(t.stroke_m) & set(sims))}
        chans = {}
        for ch in CHANNELS:
            chans[ch] = {}
            for leg, x in getattr(t, ch).items():
                if leg not in runs:
                    chans[ch][leg] = x
                    continue
                clean = np.interp(time, runs[leg]["time_s"], runs[leg][ch])
                chans[ch][leg] = clean + series_noise(x, models.get(ch), rng)
        tests.append(dataclasses.replace(t, **chans))
    return dataclasses.replace(dataset, tests=tuple(tests))


def channel_noise_models(dataset: Dataset) -> dict:
    """channel -> its AR noise model (:func:`lsdjax.data.estimate_noise`), pooled over every drop's legs'
    free falls, as :func:`lsdjax.diagnose` models each channel: one free fall holds a few hundred samples,
    too few to tell a colour from chance (a spurious low-order model passes the filter whole)."""
    quiet = [(t, free_fall_mask(t.time_s, t.stroke_m.values())) for t in dataset.drops()]
    out = {}
    for ch in CHANNELS:
        series = [(np.asarray(x), q) for t, q in quiet for x in getattr(t, ch).values()]
        if series:
            out[ch] = estimate_noise([x[q] for x, q in series if np.any(q)], fallback=np.concatenate([x for x, _ in series]))
    return out


def series_noise(x, model, rng) -> np.ndarray:
    """A draw of noise as long as ``x``: of the AR ``model`` (a :class:`lsdjax.data.ChannelNoise`, started a
    thousand samples early so it is stationary), or, without one, white at ``x``'s second-difference level."""
    from scipy.signal import lfilter

    x = np.asarray(x, dtype=np.float64)
    if model is None:
        return noise_rms(x) * rng.standard_normal(x.size)
    burn = 1000 if model.order else 0
    return lfilter([1.0], np.asarray(model.ar), model.sigma * rng.standard_normal(x.size + burn))[burn:]


def local_model_bias(dataset: Dataset, dampers, base: Parameters, qs, drop, *, window: int = 31, gains: bool = True,
                     seed: int = 0, model: DamperModel = DamperModel(), progress=None, checkpoint=None,
                     resume=None, noise: str = "recorded") -> LocalModelBias:
    """The drop stage's bias at the fitted sets (module docstring): the stage rerun on
    :func:`simulated_drops` of the sets the quasi-static and drop stages found (``qs``, ``drop``).
    ``progress``, ``checkpoint``, ``resume``: the rerun stage's, as for :func:`._stages.drop_stage`;
    ``noise``: the simulated noise, as for :func:`simulated_drops`."""
    from ._stages import combine, drop_stage

    fitted = [d for d in dampers if d in drop.params]
    sets, _, _, _ = combine(fitted, qs, drop)
    sim = simulated_drops(dataset, sets, base, seed=seed, model=model, noise=noise)
    # started from the fitted values: the simulation's optimum is within the bias (a per cent or two) of them
    again = drop_stage(sim, fitted, base, qs, window=window, gains=gains, model=model, progress=progress,
                       checkpoint=checkpoint, resume=resume,
                       start={d: {n: sets[d][n] for n in drop.names} for d in fitted}, start_rrms=False)
    cd, cd_se, g, g_se = {}, {}, {}, {}
    for d in fitted:
        if d not in again.params:
            continue
        truth = sets[d]["discharge_coefficient"]
        cd[d] = again.params[d]["discharge_coefficient"] / truth
        cd_se[d] = again.std_error[d]["discharge_coefficient"] / truth
        gain, se = again.nuisance.get(d, {}).get("main_force_gain", (1.0, 0.0))
        g[d], g_se[d] = gain, se
    pooled = _homogeneous(cd, cd_se) and (not gains or _homogeneous(g, g_se))
    if pooled:
        cd, cd_se = _pool(cd, cd_se)
        if gains:
            g, g_se = _pool(g, g_se)
    return LocalModelBias(cd, cd_se, g, g_se, seed, pooled)


def _homogeneous(values: dict, errors: dict, z: float = 2.326) -> bool:
    """Whether the values agree within their errors: their chi-square about the weighted mean below its
    99 % quantile (Wilson-Hilferty); a single value, or one without a positive error, is not pooled."""
    n = len(values)
    if n < 2 or any(not errors[k] > 0 for k in values):
        return False
    mean, _ = _weighted_mean(values, errors)
    chi2 = sum((values[k] - mean) ** 2 / errors[k] ** 2 for k in values)
    dof = n - 1
    q = dof * (1 - 2 / (9 * dof) + z * np.sqrt(2 / (9 * dof))) ** 3
    return chi2 <= q


def _weighted_mean(values: dict, errors: dict):
    """The inverse-variance weighted mean of ``values`` and its standard error."""
    w = {k: 1.0 / errors[k] ** 2 for k in values}
    return sum(w[k] * values[k] for k in values) / sum(w.values()), 1.0 / np.sqrt(sum(w.values()))


def _pool(values: dict, errors: dict):
    """The weighted mean of ``values`` and its standard error, given to every key."""
    mean, se = _weighted_mean(values, errors)
    return {k: float(mean) for k in values}, {k: float(se) for k in values}


def calibrated(drop, bias: LocalModelBias):
    """A copy of the drop stage's result with each damper's discharge coefficient and main-force gain
    divided by their bias factors, and the factors' standard errors added to theirs in quadrature
    (relative errors: ``(se / x)^2 + (se_f / f)^2``)."""
    params = {d: dict(v) for d, v in drop.params.items()}
    se = {d: dict(v) for d, v in drop.std_error.items()}
    nuisance = {d: dict(v) for d, v in getattr(drop, "nuisance", {}).items()}
    for d, f in bias.cd_factor.items():
        if d not in params:
            continue
        cd = params[d]["discharge_coefficient"]
        rel = se[d]["discharge_coefficient"] / cd
        params[d]["discharge_coefficient"] = cd / f
        se[d]["discharge_coefficient"] = cd / f * float(np.hypot(rel, bias.cd_factor_se[d] / f))
        if "main_force_gain" in nuisance.get(d, {}):
            g, g_se = nuisance[d]["main_force_gain"]
            gf = bias.gain_factor[d]
            nuisance[d]["main_force_gain"] = (g / gf, g / gf * float(np.hypot(g_se / g, bias.gain_factor_se[d] / gf)))
    return dataclasses.replace(drop, params=params, std_error=se, nuisance=nuisance)
