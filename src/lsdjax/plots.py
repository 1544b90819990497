"""Figures shared by the command lines, reports and notebooks (matplotlib, Agg canvas).

Conventions every figure follows: each axis label carries its unit in brackets (``[-]`` for a
dimensionless quantity); stroke is drawn in mm, time in s, forces in N, accelerations in
m/s^2; every model-vs-measured overlay has a residual panel under it (measured - model, in the
overlay's units) that shares its x axis.

Each ``build_<name>`` function returns the :class:`matplotlib.figure.Figure` (or a dict of
them) for a notebook to show or a test to inspect; ``<name>`` saves the same figure as PNG and
returns the path.  No pyplot and no global matplotlib state: every figure has its own Agg
canvas, so importing this module selects no backend, and matplotlib itself is imported only
when a figure is built.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CHANNELS",
    "quantity",
    "axis_label",
    "new_figure",
    "overlay_axes",
    "draw_overlay",
    "build_drop_overview",
    "drop_overview",
    "build_qs_overlays",
    "qs_overlays",
    "build_local_overlays",
    "local_overlays",
    "build_validation_overlays",
    "validation_overlays",
    "build_loss_curves",
    "loss_curves",
    "build_sweep_figures",
    "sweep_figures",
]

#: Channel name -> (quantity, plotted unit, factor from the stored SI value to the plotted unit).
CHANNELS: dict[str, tuple[str, str, float]] = {
    "stroke_m": ("stroke", "mm", 1e3),
    "main_force_N": ("main strut force", "N", 1.0),
    "aux_force_N": ("aux strut force", "N", 1.0),
    "accel_m_s2": ("body acceleration", "m/s$^2$", 1.0),
    "qs_force_N": ("quasi-static force", "N", 1.0),
}

#: Unit suffix of a name -> (plotted unit, factor from the SI value), longest suffix first.
_SUFFIXES = (("_m_s2", "m/s$^2$", 1.0), ("_m_s", "m/s", 1.0), ("_Pa", "Pa", 1.0), ("_N", "N", 1.0),
             ("_m", "mm", 1e3), ("_s", "s", 1.0))


def quantity(name: str) -> tuple[str, str, float]:
    """``(quantity, unit, factor)`` for a channel or output name such as ``"max_stroke_m"``.

    A channel of :data:`CHANNELS` gets its entry; any other name is read by its unit suffix
    (``_m_s2``, ``_m_s``, ``_Pa``, ``_N``, ``_m``, ``_s``; a length in m is plotted in mm) with
    the rest of the name, underscores as spaces, as the quantity; a name without a unit suffix
    is dimensionless (unit ``"-"``).  Multiply the stored value by ``factor`` to plot it.
    """
    if name in CHANNELS:
        return CHANNELS[name]
    for suffix, unit, factor in _SUFFIXES:
        if name.endswith(suffix):
            return name[: -len(suffix)].replace("_", " "), unit, factor
    return name.replace("_", " "), "-", 1.0


def axis_label(what: str, unit: str) -> str:
    """``"what [unit]"``: the one form of an axis label with its unit."""
    return f"{what} [{unit}]"


def new_figure(width: float, height: float):
    """A :class:`~matplotlib.figure.Figure` of ``width`` x ``height`` inches with its own Agg canvas
    and constrained layout (no pyplot, so no figure manager and no global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), constrained_layout=True)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path, dpi: int = 100) -> Path:
    """Save ``fig`` as PNG at ``path``; returns the path."""
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    return path


def overlay_axes(fig, spec):
    """Split the subplot ``spec`` of ``fig`` into an overlay axes and, under it, a residual axes a
    third of its height that shares its x axis; returns ``(overlay, residual)``.

    The axes are labelled ``"overlay"`` and ``"residual"`` (:meth:`~matplotlib.axes.Axes.get_label`)
    so a reader of the figure can pair them; the overlay's x tick labels are hidden, the
    residual panel carries the x axis.
    """
    sub = spec.subgridspec(2, 1, height_ratios=(3, 1))
    ax = fig.add_subplot(sub[0])
    res = fig.add_subplot(sub[1], sharex=ax)
    ax.set_label("overlay")
    res.set_label("residual")
    ax.tick_params(labelbottom=False)
    return ax, res


def draw_overlay(
    ax,
    res,
    x: Any,
    measured: Any,
    models: Sequence[tuple[Any, str, Mapping[str, Any]]],
    *,
    what: str,
    unit: str,
    xlabel: str,
    x_model: Any = None,
    measured_label: str = "recording",
    points: bool = False,
) -> None:
    """Draw ``measured`` and each model on ``ax`` and ``measured - model`` on ``res`` below it.

    ``x`` and ``measured`` are in the plotted units already (``measured`` may be None: a channel
    not recorded, drawn as the models alone with a note in the residual panel); ``models`` is a
    sequence of ``(values, legend label, line keywords)``, each of the length of ``measured``;
    ``x_model`` is the models' abscissa when it differs from the recording's (a force-stroke
    loop: then the residual, taken sample by sample, is drawn against the recording's ``x``).
    ``points`` draws the recording and the residual as dots (a dense loop).  The lines carry
    gids ``"measured"``, ``"model"`` and ``"residual"``.  Labels: ``what [unit]`` on the overlay,
    ``measured - model [unit]`` (on two lines) and ``xlabel`` on the residual panel.
    """
    x = np.asarray(x, dtype=np.float64)
    xm = x if x_model is None else np.asarray(x_model, dtype=np.float64)
    style = {"ls": "none", "marker": ".", "ms": 1.5} if points else {"ls": "-", "lw": 0.6}
    if measured is not None:
        measured = np.asarray(measured, dtype=np.float64)
        ax.plot(x, measured, color="0.5", gid="measured", label=measured_label, **style)
    for values, label, kw in models:
        ax.plot(xm, np.asarray(values, dtype=np.float64), gid="model", label=label, **{"lw": 1.0, **dict(kw)})
    ax.set_ylabel(axis_label(what, unit))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    res.axhline(0.0, color="0.3", lw=0.6, gid="zero")
    if measured is not None:
        for values, _, kw in models:
            res.plot(x, measured - np.asarray(values, dtype=np.float64), gid="residual",
                     **{**style, "color": dict(kw).get("color", "C3")})
    else:
        res.text(0.5, 0.5, "not recorded: no residual", transform=res.transAxes, ha="center", va="center", fontsize=7)
    res.set_ylabel("measured - model\n" + f"[{unit}]")
    res.set_xlabel(xlabel)
    res.grid(alpha=0.3)


def _grid(n: int, width: float = 4.2, height: float = 3.0):
    """A figure of ``n`` panels, two columns; returns ``(fig, axes)`` (unused cells hidden)."""
    n = max(int(n), 1)
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig = new_figure(width * cols, height * rows)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def _overlay_grid(n: int, width: float = 4.6, height: float = 4.0):
    """A figure of ``n`` overlay panels with residual panels, two columns; returns ``(fig, [(overlay, residual), ...])``."""
    n = max(int(n), 1)
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig = new_figure(width * cols, height * rows)
    gs = fig.add_gridspec(rows, cols)
    return fig, [overlay_axes(fig, gs[k // cols, k % cols]) for k in range(n)]


def build_drop_overview(drops: dict, qs: dict | None, title: str = "lsdjax simulation (SYNTHETIC)"):
    """Main and aux strut forces, stroke and body acceleration against time per condition, and
    the quasi-static force-stroke loop if ``qs`` is given (simulated curves only: no overlay).

    ``drops[condition]`` holds ``time_s``, ``main_force_N``, ``aux_force_N``, ``stroke_m`` and
    ``accel_m_s2``; ``qs`` holds ``stroke_m`` and ``damper_force_N`` (the damper port, compression
    positive; drawn negated, tension positive like the recorded force channels).
    """
    n = 5 if qs is not None else 4
    fig = new_figure(8, 2.3 * n)
    axes = fig.subplots(n, 1)
    for cond, d in sorted(drops.items()):
        t = d["time_s"]
        lab = f"condition {cond}"
        axes[0].plot(t, d["main_force_N"], label=lab)
        axes[1].plot(t, d["aux_force_N"], label=lab)
        axes[2].plot(t, 1e3 * np.asarray(d["stroke_m"]), label=lab)
        axes[3].plot(t, d["accel_m_s2"], label=lab)
    labels = ("main strut force [N]\n(tension +)", "aux strut force [N]\n(tension +)", "stroke [mm]",
              "body accel [m/s$^2$]")
    for ax, yl in zip(axes[:4], labels):
        ax.set_ylabel(yl)
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if qs is not None:
        axes[4].plot(1e3 * np.asarray(qs["stroke_m"]), -np.asarray(qs["damper_force_N"]))
        axes[4].set_xlabel("stroke [mm]")
        axes[4].set_ylabel("quasi-static force [N]\n(tension +)")
        axes[4].grid(alpha=0.3)
    fig.suptitle(title)
    return fig


def drop_overview(drops: dict, qs: dict | None, path: Path, title: str = "lsdjax simulation (SYNTHETIC)") -> Path:
    """:func:`build_drop_overview` saved as PNG at ``path``; returns the path."""
    return _save(build_drop_overview(drops, qs, title), path, dpi=110)


def build_qs_overlays(curves: dict):
    """Fig 7 analogue: quasi-static force against stroke, measured and fitted, one panel per
    damper, with the residual against stroke under each.

    ``curves[damper] = (stroke_m, measured_N, model_N)`` (tension positive; plotted compression
    up, so the residual panel shows ``(-measured) - (-model)`` in N).
    """
    fig, pairs = _overlay_grid(len(curves))
    for (ax, res), (d, (s, meas, model)) in zip(pairs, sorted(curves.items())):
        draw_overlay(ax, res, 1e3 * np.asarray(s), -np.asarray(meas), [(-np.asarray(model), "fitted model", {"color": "C3", "lw": 1.2})],
                     what="force (compression +)", unit="N", xlabel="stroke [mm]", points=True)
        ax.set_title(f"damper {d}")
    return fig


def qs_overlays(curves: dict, path: Path) -> Path:
    """:func:`build_qs_overlays` saved as PNG at ``path``; returns the path."""
    return _save(build_qs_overlays(curves), path)


def build_local_overlays(curves: dict):
    """Fig 10 analogue: local damper model's main strut force against time, with the residual under
    each panel; ``curves[(damper, condition)] = (t_s, measured_N, model_N)``."""
    fig, pairs = _overlay_grid(len(curves))
    for (ax, res), ((d, c), (t, meas, model)) in zip(pairs, sorted(curves.items())):
        draw_overlay(ax, res, t, meas, [(model, "local model", {"color": "C3"})],
                     what="main strut force", unit="N", xlabel="time [s]")
        ax.set_title(f"damper {d}, condition {c}")
    return fig


def local_overlays(curves: dict, path: Path) -> Path:
    """:func:`build_local_overlays` saved as PNG at ``path``; returns the path."""
    return _save(build_local_overlays(curves), path)


#: The validation figures: file suffix -> channel drawn against time.
_VALIDATION = (("force", "main_force_N"), ("aux", "aux_force_N"), ("accel", "accel_m_s2"))


def build_validation_overlays(rows: dict) -> dict:
    """Figs 11-14 analogues: the 3-DOF model with the mean set against the legs' mean.

    ``rows[condition] = {"t": time_s, "measured": {channel: array | None}, "model": {channel: array}}``
    with the channels ``stroke_m``, ``main_force_N``, ``aux_force_N``, ``accel_m_s2`` (SI units).
    Returns ``{"force": fig, "force_stroke": fig, "aux": fig, "accel": fig}``: main force, aux
    force and acceleration against time, and main force against stroke (in mm; its residual
    panel is the force residual, sample by sample, against the recorded stroke); one overlay
    and residual panel per condition.  A channel not recorded is drawn as the model alone.
    """
    figs = {}
    for suffix, ch in _VALIDATION:
        what, unit, k = CHANNELS[ch]
        fig, pairs = _overlay_grid(len(rows))
        for (ax, res), (c, r) in zip(pairs, sorted(rows.items())):
            meas = r["measured"].get(ch)
            draw_overlay(ax, res, r["t"], None if meas is None else k * np.asarray(meas),
                         [(k * np.asarray(r["model"][ch]), "3-DOF model, mean set", {"color": "k"})],
                         what=what, unit=unit, xlabel="time [s]", measured_label="recording (mean of legs)")
            ax.set_title(f"condition {c}")
        figs[suffix] = fig
    fig, pairs = _overlay_grid(len(rows))
    for (ax, res), (c, r) in zip(pairs, sorted(rows.items())):
        ms, mf = r["measured"].get("stroke_m"), r["measured"].get("main_force_N")
        recorded = ms is not None and mf is not None
        x = 1e3 * np.asarray(ms if recorded else r["model"]["stroke_m"])
        draw_overlay(ax, res, x, np.asarray(mf) if recorded else None,
                     [(r["model"]["main_force_N"], "3-DOF model", {"color": "k"})],
                     what="main strut force", unit="N", xlabel="stroke [mm]",
                     x_model=1e3 * np.asarray(r["model"]["stroke_m"]))
        ax.set_title(f"condition {c}")
    figs["force_stroke"] = fig
    return {key: figs[key] for key in ("force", "force_stroke", "aux", "accel")}


def validation_overlays(rows: dict, path_prefix: Path) -> list[Path]:
    """:func:`build_validation_overlays` saved as ``<prefix>_force.png``, ``_force_stroke.png``,
    ``_aux.png``, ``_accel.png``; returns the paths in that order."""
    return [_save(fig, Path(f"{path_prefix}_{key}.png")) for key, fig in build_validation_overlays(rows).items()]


def build_loss_curves(histories: dict):
    """RRMS against iteration for each stage and damper; ``histories[stage] = (dampers, (iters, dampers) cost)``
    where the cost is the squared combined RRMS."""
    fig, axes = _grid(len(histories))
    for ax, (stage, (dampers, hist)) in zip(axes, histories.items()):
        for k, d in enumerate(dampers):
            ax.semilogy(np.sqrt(np.asarray(hist)[:, k]), marker=".", label=f"damper {d}")
        ax.set_title(f"{stage} stage")
        ax.set_xlabel("Levenberg-Marquardt iteration [-]")
        ax.set_ylabel("combined RRMS [-]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    return fig


def loss_curves(histories: dict, path: Path) -> Path:
    """:func:`build_loss_curves` saved as PNG at ``path``; returns the path."""
    return _save(build_loss_curves(histories), path)


def build_sweep_figures(outputs, names, envelopes, t, sens) -> dict:
    """Histograms of the first five outputs (each in the unit of :func:`quantity`: lengths in mm),
    quantile envelopes of main force [N] and stroke [mm] against time (when ``envelopes``, shape
    ``(samples, 2, len(t))`` in N and m, is not empty) and the sensitivity bars of the peak main
    force.  Returns ``{"histograms": fig, "envelopes": fig, "sensitivity": fig}`` (no
    ``"envelopes"`` without envelopes)."""
    figs = {}
    outputs = np.asarray(outputs, dtype=np.float64)
    fig, axes = _grid(5, 3.6, 2.6)
    for j, ax in enumerate(axes):
        what, unit, k = quantity(names[j])
        ax.hist(k * outputs[:, j], bins=40, color="C0")
        ax.set_xlabel(axis_label(what, unit))
        ax.set_ylabel("samples [-]")
    figs["histograms"] = fig
    if len(envelopes):
        envelopes = np.asarray(envelopes, dtype=np.float64)
        fig, axes = _grid(2, 5, 3)
        for k, (ax, (label, scale)) in enumerate(zip(axes, (("main strut force [N]", 1.0), ("stroke [mm]", 1e3)))):
            q = scale * np.quantile(envelopes[:, k, :], [0.01, 0.5, 0.99], axis=0)
            ax.fill_between(t, q[0], q[2], alpha=0.3, label="1-99 %")
            ax.plot(t, q[1], label="median")
            ax.set_xlabel("time from 1 mm above ground [s]")
            ax.set_ylabel(label)
            ax.legend(fontsize=7)
        figs["envelopes"] = fig
    fig = new_figure(6, 3.5)
    ax = fig.subplots()
    items = sorted(sens["peak_main_force_N"].items(), key=lambda kv: abs(kv[1]))
    ax.barh([k for k, _ in items], [v for _, v in items])
    ax.set_xlabel("d log(peak main force) / d log(parameter) [-]")
    ax.set_ylabel("parameter")
    figs["sensitivity"] = fig
    return figs


def sweep_figures(outputs, names, envelopes, t, sens, out_dir: Path) -> list[Path]:
    """:func:`build_sweep_figures` saved as ``histograms.png``, ``envelopes.png`` (when there are
    envelopes) and ``sensitivity.png`` in ``out_dir``; returns the paths in that order."""
    out_dir = Path(out_dir)
    return [_save(fig, out_dir / f"{key}.png") for key, fig in build_sweep_figures(outputs, names, envelopes, t, sens).items()]
