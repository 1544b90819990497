"""Figures of a diagnosis: the mismatch map, the residual spectra and the model-vs-recording overlays.

Each ``build_<name>`` function returns a :class:`matplotlib.figure.Figure` drawn on its own Agg
canvas (:func:`lsdjax.plots.new_figure`: no pyplot, no global matplotlib state); the
``<name>_figure`` function saves it as PNG and returns the path.  The figures follow the
conventions of :mod:`lsdjax.plots`: units in brackets on every axis, stroke in mm, time in s,
and a residual panel (measured - model) under every overlay.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..plots import axis_label, draw_overlay, new_figure, overlay_axes, quantity
from ._noise import noise_rms
from ._phases import PHASE_NAMES
from ._prose import _x
from ._spectra import BAND_FACTOR, residual_spectrum
from ._statistics import _CHANNEL_ORDER, _sort_key

if TYPE_CHECKING:  # annotations only: _locate imports this module to re-export its figures
    from ._locate import ChannelResidual, Located

__all__ = [
    "build_mismatch_map",
    "mismatch_map_figure",
    "build_spectra",
    "spectra_figure",
    "build_overlays",
    "overlay_figure",
]


def build_mismatch_map(located: Located):
    """Heat map of the mismatch: rows = (test, channel, damper), columns = the whole record and
    each phase, colour = residual rms / noise floor (log scale; 1 = noise), with the values
    written in; a side panel gives each row's spectral peak frequency in Hz (filled marker:
    above 3x the noise floor)."""
    from matplotlib.colors import LogNorm

    rows = sorted(located.channels, key=_sort_key)
    names: list[str] = []
    for c in rows:
        for p in c.phases:
            if p.name not in names:
                names.append(p.name)
    canon = [n for n in PHASE_NAMES if n in names] + [n for n in names if n not in PHASE_NAMES]
    cols = ["whole"] + canon
    z = np.full((len(rows), len(cols)), np.nan)
    for i, c in enumerate(rows):
        z[i, 0] = c.excess
        for p in c.phases:
            if p.n > 0:
                z[i, cols.index(p.name)] = p.excess
    finite = z[np.isfinite(z) & (z > 0)]
    vmax = max(3.0, float(finite.max()) if finite.size else 3.0)
    h = max(3.0, 0.28 * len(rows) + 1.6)
    fig = new_figure(11.0, h)
    gs = fig.add_gridspec(1, 2, width_ratios=[3.2, 1.0])
    ax = fig.add_subplot(gs[0, 0])
    zz = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    import matplotlib

    cmap = matplotlib.colormaps["magma_r"].with_extremes(under="white", bad="white")
    im = ax.imshow(zz, aspect="auto", cmap=cmap, norm=LogNorm(vmin=1.0, vmax=vmax), interpolation="nearest")
    ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right")
    ax.set_yticks(range(len(rows)), [c.label for c in rows], fontsize=7)
    ax.set_xlabel("part of the record (whole, or phase)")
    ax.set_ylabel("test, channel (damper)")
    if len(rows) <= 60:
        for i in range(len(rows)):
            for j in range(len(cols)):
                if np.isfinite(z[i, j]):
                    v = z[i, j]
                    ax.text(j, i, _x(v), ha="center", va="center", fontsize=6,
                            color="white" if v > math.sqrt(vmax) * 1.3 else "black")
    cb = fig.colorbar(im, ax=ax, shrink=0.8, extend="min")
    cb.set_label("residual rms / noise floor [-] (white: below 1)")
    ax.set_title(f"mismatch map (significant: > {located.threshold:g}x)")
    ax2 = fig.add_subplot(gs[0, 1], sharey=ax)
    for i, c in enumerate(rows):
        sp = c.spectrum
        f = max(sp.peak_hz, sp.resolution_hz / 2)
        ax2.plot([f], [i], "o", color="C3" if sp.significant else "0.6",
                 mfc="C3" if sp.significant else "none", ms=5)
        if sp.significant and sp.band_lo_hz is not None:
            ax2.plot([max(sp.band_lo_hz, sp.resolution_hz / 2), max(sp.band_hi_hz, sp.resolution_hz / 2)], [i, i],
                     "-", color="C3", lw=1, alpha=0.6)
    ax2.set_xscale("log")
    ax2.set_xlabel("spectral peak [Hz]")
    ax2.grid(alpha=0.3, which="both")
    ax2.tick_params(labelleft=False)
    ax2.set_title("peak (filled: > 3x floor)", fontsize=9)
    ax.set_ylim(len(rows) - 0.5, -0.5)
    return fig


def mismatch_map_figure(located: Located, path: str | Path) -> Path:
    """:func:`build_mismatch_map` saved as PNG at ``path``; returns the path."""
    path = Path(path)
    build_mismatch_map(located).savefig(path, dpi=110)
    return path


def build_spectra(
    residuals_before: Sequence[ChannelResidual],
    residuals_after: Sequence[ChannelResidual],
    labels: tuple[str, str] = ("before", "after"),
    smooth_bins: int = 9,
):
    """Residual amplitude spectral densities before/after (e.g. two models), one panel per
    channel kind (channel name), power-averaged over the channels of that kind, with the
    noise floor as a dashed line: the channels' modelled noise spectrum (:class:`lsdjax.data.ChannelNoise`)
    where they carry one, else the white level ``sqrt(2 sigma^2 / fs)`` (sigma: :func:`noise_rms` of
    the measured signals).  Spectra of channels of one kind are interpolated onto the
    frequency grid of the first one.  Each panel is in its channel's plotted unit per
    sqrt(Hz) (:func:`lsdjax.plots.quantity`: stroke in mm/sqrt(Hz), forces in N/sqrt(Hz))."""
    kinds: list[str] = []
    for r in list(residuals_before) + list(residuals_after):
        if r.channel not in kinds:
            kinds.append(r.channel)
    kinds.sort(key=lambda k: _CHANNEL_ORDER.index(k) if k in _CHANNEL_ORDER else len(_CHANNEL_ORDER))
    n = max(1, len(kinds))
    ncol = min(3, n)
    nrow = (n + ncol - 1) // ncol
    fig = new_figure(4.3 * ncol, 3.2 * nrow)
    axes = [fig.add_subplot(nrow, ncol, i + 1) for i in range(n)]

    def avg(rs: Sequence[ChannelResidual]):
        grid = None
        acc, floors = [], []
        for r in rs:
            fs = 1.0 / float(np.median(np.diff(r.time_s)))
            f, p = residual_spectrum(r.residual, fs, smooth_bins)
            if grid is None:
                grid = f
            acc.append(np.interp(grid, f, p))
            if r.noise is not None:  # the modelled noise spectrum (lsdjax.data.ChannelNoise)
                floors.append(r.noise.psd(grid, fs))
            else:
                sig = noise_rms(r.measured)
                floors.append(np.full(grid.shape, 2.0 * sig * sig / fs))
        if grid is None:
            return None
        return grid, np.sqrt(np.mean(acc, axis=0)), np.sqrt(np.mean(floors, axis=0))

    for ax, k in zip(axes, kinds):
        what, unit, scale = quantity(k)
        floor = None
        for rs, lab, col in ((residuals_before, labels[0], "C0"), (residuals_after, labels[1], "C3")):
            out = avg([r for r in rs if r.channel == k])
            if out is None:
                continue
            f, a, fl = out
            a, fl = scale * a, scale * fl
            m = f > 0
            ax.loglog(f[m], a[m], "-", color=col, lw=1.1, label=f"{lab} ({sum(r.channel == k for r in rs)} ch)")
            if floor is None:
                floor = (f[m], fl[m])
        if floor is not None:
            ax.loglog(floor[0], floor[1], color="0.3", ls="--", lw=1, label="noise floor")
            ax.loglog(floor[0], BAND_FACTOR * floor[1], color="0.6", ls=":", lw=1, label=f"{BAND_FACTOR:.0f}x floor")
        ax.set_title(f"{what} ({k})")
        ax.set_xlabel("frequency [Hz]")
        asd_unit = (f"({unit})" if "/" in unit else unit) + r"/$\sqrt{\mathrm{Hz}}$"  # a compound unit in parentheses
        ax.set_ylabel(axis_label("residual ASD", asd_unit))
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    return fig


def spectra_figure(
    residuals_before: Sequence[ChannelResidual],
    residuals_after: Sequence[ChannelResidual],
    path: str | Path,
    labels: tuple[str, str] = ("before", "after"),
    smooth_bins: int = 9,
) -> Path:
    """:func:`build_spectra` saved as PNG at ``path``; returns the path."""
    path = Path(path)
    build_spectra(residuals_before, residuals_after, labels, smooth_bins).savefig(path, dpi=110)
    return path


#: The channels of the diagnosis overlays, one row each, top to bottom.
_OVERLAY_CHANNELS = ("main_force_N", "aux_force_N", "stroke_m", "accel_m_s2")


def build_overlays(diag: Any, xlim_s: tuple[float, float] | None = (0.05, 0.5)):
    """Recording, the fitted paper's model and (when an effect was found) the improved model against
    time, one column per drop condition and one row per channel (main force, aux force, stroke,
    body acceleration), each with its residual panel (measured - model for each model) under it.

    ``diag`` provides ``residuals_before`` and ``residuals_after`` (sequences of
    :class:`~._locate.ChannelResidual`, the latter empty when nothing was found) and ``finding``
    (the found effect's label).  The lowest-numbered leg is drawn for the leg channels.
    Units: forces in N, stroke in mm, acceleration in m/s^2, time in s; ``xlim_s`` is the time
    window shown (None: the whole record).
    """
    before = {(r.condition, r.damper, r.channel): r for r in diag.residuals_before}
    after = {(r.condition, r.damper, r.channel): r for r in diag.residuals_after}
    conds = sorted({k[0] for k in before})
    legs = [k[1] for k in before if k[1] is not None]
    leg = min(legs) if legs else None
    fig = new_figure(6.0 * max(len(conds), 1), 3.8 * len(_OVERLAY_CHANNELS))
    gs = fig.add_gridspec(len(_OVERLAY_CHANNELS), max(len(conds), 1))
    for j, c in enumerate(conds):
        for i, ch in enumerate(_OVERLAY_CHANNELS):
            key = (c, None if ch == "accel_m_s2" else leg, ch)
            if key not in before:
                continue
            ax, res = overlay_axes(fig, gs[i, j])
            what, unit, scale = quantity(ch)
            r = before[key]
            models = [(scale * r.model, "paper's model (fitted)", {"color": "C0"})]
            if key in after:
                models.append((scale * after[key].model, f"with {diag.finding}", {"color": "C3", "ls": "--"}))
            draw_overlay(ax, res, r.time_s, scale * r.measured, models, what=what, unit=unit, xlabel="time [s]",
                         measured_label="recorded")
            ax.set_title(f"drop c{c} {what}" + ("" if key[1] is None else f" (leg {key[1]})"), fontsize=9)
            if xlim_s is not None:
                ax.set_xlim(*xlim_s)
            if not (i == 0 and j == 0):
                ax.get_legend().remove()
    return fig


def overlay_figure(diag: Any, path: str | Path) -> Path:
    """:func:`build_overlays` saved as PNG at ``path``; returns the path."""
    path = Path(path)
    build_overlays(diag).savefig(path, dpi=110)
    return path
