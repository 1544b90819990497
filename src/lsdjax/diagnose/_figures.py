"""Figures of a located mismatch: the mismatch map and the residual spectra (matplotlib, Agg canvas).

Each figure is drawn on its own :class:`matplotlib.figure.Figure` with an Agg canvas (no
pyplot, no global matplotlib state) and saved as PNG.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ._noise import noise_rms
from ._phases import PHASE_NAMES
from ._prose import _unit, _x
from ._spectra import BAND_FACTOR, residual_spectrum
from ._statistics import _CHANNEL_ORDER, _sort_key

if TYPE_CHECKING:  # annotations only: _locate imports this module to re-export its figures
    from ._locate import ChannelResidual, Located

__all__ = ["mismatch_map_figure", "spectra_figure"]


def _new_figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), constrained_layout=True)
    FigureCanvasAgg(fig)
    return fig


def mismatch_map_figure(located: Located, path: str | Path) -> Path:
    """Heat map of the mismatch: rows = (test, channel, damper), columns = the whole record and
    each phase, colour = residual rms / noise floor (log scale; 1 = noise), with the values
    written in; a side panel gives each row's spectral peak frequency (filled marker: above 3x
    the noise floor).  Saved as PNG (Agg backend, no global matplotlib state); returns the path."""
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
    fig = _new_figure(11.0, h)
    gs = fig.add_gridspec(1, 2, width_ratios=[3.2, 1.0])
    ax = fig.add_subplot(gs[0, 0])
    zz = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    import matplotlib

    cmap = matplotlib.colormaps["magma_r"].with_extremes(under="white", bad="white")
    im = ax.imshow(zz, aspect="auto", cmap=cmap, norm=LogNorm(vmin=1.0, vmax=vmax), interpolation="nearest")
    ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right")
    ax.set_yticks(range(len(rows)), [c.label for c in rows], fontsize=7)
    if len(rows) <= 60:
        for i in range(len(rows)):
            for j in range(len(cols)):
                if np.isfinite(z[i, j]):
                    v = z[i, j]
                    ax.text(j, i, _x(v), ha="center", va="center", fontsize=6,
                            color="white" if v > math.sqrt(vmax) * 1.3 else "black")
    cb = fig.colorbar(im, ax=ax, shrink=0.8, extend="min")
    cb.set_label("residual rms / noise floor (white: below 1)")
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
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path


def spectra_figure(
    residuals_before: Sequence[ChannelResidual],
    residuals_after: Sequence[ChannelResidual],
    path: str | Path,
    labels: tuple[str, str] = ("before", "after"),
    smooth_bins: int = 9,
) -> Path:
    """Residual amplitude spectral densities before/after (e.g. two models), one panel per
    channel kind (channel name), power-averaged over the channels of that kind, with the
    noise-floor level ``sqrt(2 sigma^2 / fs)`` (sigma: :func:`noise_rms` of the measured
    signals) as a dashed line.  Spectra of channels of one kind are interpolated onto the
    frequency grid of the first one.  Saved as PNG; returns the path."""
    kinds: list[str] = []
    for r in list(residuals_before) + list(residuals_after):
        if r.channel not in kinds:
            kinds.append(r.channel)
    kinds.sort(key=lambda k: _CHANNEL_ORDER.index(k) if k in _CHANNEL_ORDER else len(_CHANNEL_ORDER))
    n = max(1, len(kinds))
    ncol = min(3, n)
    nrow = (n + ncol - 1) // ncol
    fig = _new_figure(4.3 * ncol, 3.2 * nrow)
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
            sig = noise_rms(r.measured)
            floors.append(2.0 * sig * sig / fs)
        if grid is None:
            return None
        return grid, np.sqrt(np.mean(acc, axis=0)), math.sqrt(float(np.mean(floors)))

    for ax, k in zip(axes, kinds):
        floor = None
        for rs, lab, col in ((residuals_before, labels[0], "C0"), (residuals_after, labels[1], "C3")):
            out = avg([r for r in rs if r.channel == k])
            if out is None:
                continue
            f, a, fl = out
            m = f > 0
            ax.loglog(f[m], a[m], "-", color=col, lw=1.1, label=f"{lab} ({sum(r.channel == k for r in rs)} ch)")
            floor = fl if floor is None else floor
        if floor is not None:
            ax.axhline(floor, color="0.3", ls="--", lw=1, label="noise floor")
            ax.axhline(BAND_FACTOR * floor, color="0.6", ls=":", lw=1, label=f"{BAND_FACTOR:.0f}x floor")
        u, _ = _unit(k)
        ax.set_title(k)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("residual ASD [unit/sqrt(Hz)]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path
