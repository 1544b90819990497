"""Figures shared by the command lines, reports and notebooks (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def drop_overview(drops: dict, qs: dict | None, path: Path, title: str = "lsdjax simulation (SYNTHETIC)") -> Path:
    """Main and aux strut forces, stroke, acceleration per condition; the quasi-static loop if given."""
    n = 5 if qs is not None else 4
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.3 * n), constrained_layout=True)
    for cond, d in sorted(drops.items()):
        t = d["time_s"]
        lab = f"condition {cond}"
        axes[0].plot(t, d["main_force_N"], label=lab)
        axes[1].plot(t, d["aux_force_N"], label=lab)
        axes[2].plot(t, 1e3 * d["stroke_m"], label=lab)
        axes[3].plot(t, d["accel_m_s2"], label=lab)
    for ax, yl in zip(axes[:4], ("main strut force [N]\n(tension +)", "aux strut force [N]\n(tension +)", "stroke [mm]", "body accel [m/s$^2$]")):
        ax.set_ylabel(yl)
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if qs is not None:
        axes[4].plot(1e3 * qs["stroke_m"], -qs["damper_force_N"])
        axes[4].set_xlabel("stroke [mm]")
        axes[4].set_ylabel("quasi-static force [N]\n(tension +)")
        axes[4].grid(alpha=0.3)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _grid(n, width=4.2, height=3.0):
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), constrained_layout=True, squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def qs_overlays(curves: dict, path: Path) -> Path:
    """Fig 7 analogue: quasi-static force vs stroke, measured and fitted, one panel per damper.

    ``curves[damper] = (stroke_m, measured_N, model_N)`` (tension positive; plotted compression up).
    """
    fig, axes = _grid(len(curves))
    for ax, (d, (s, meas, model)) in zip(axes, sorted(curves.items())):
        ax.plot(1e3 * s, -meas, ".", ms=1.5, color="0.5", label="recording")
        ax.plot(1e3 * s, -model, "-", lw=1.2, color="C3", label="fitted model")
        ax.set_title(f"damper {d}")
        ax.set_xlabel("stroke [mm]")
        ax.set_ylabel("force [N] (compression +)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def local_overlays(curves: dict, path: Path) -> Path:
    """Fig 10 analogue: local damper force vs time; ``curves[(damper, condition)] = (t, measured, model)``."""
    fig, axes = _grid(len(curves))
    for ax, ((d, c), (t, meas, model)) in zip(axes, sorted(curves.items())):
        ax.plot(t, meas, "-", lw=0.6, color="0.5", label="recording")
        ax.plot(t, model, "-", lw=1.0, color="C3", label="local model")
        ax.set_title(f"damper {d}, condition {c}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("main strut force [N]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def validation_overlays(rows: dict, path_prefix: Path) -> list[Path]:
    """Figs 11-14 analogues: 3-DOF model with the mean set against the legs' mean.

    ``rows[condition] = {"t": ..., "measured": {channel: array|None}, "model": {channel: array}}``.
    Writes ``<prefix>_force.png``, ``_force_stroke.png``, ``_aux.png``, ``_accel.png``.
    """
    out = []
    specs = [("force", "main_force_N", "main strut force [N]"), ("aux", "aux_force_N", "aux strut force [N]"),
             ("accel", "accel_m_s2", "body acceleration [m/s$^2$]")]
    for suffix, ch, label in specs:
        fig, axes = _grid(len(rows))
        for ax, (c, r) in zip(axes, sorted(rows.items())):
            if r["measured"].get(ch) is not None:
                ax.plot(r["t"], r["measured"][ch], "-", lw=0.6, color="0.5", label="recording (mean of legs)")
            ax.plot(r["t"], r["model"][ch], "-", lw=1.0, color="k", label="3-DOF model, mean set")
            ax.set_title(f"condition {c}")
            ax.set_xlabel("time [s]")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        p = Path(f"{path_prefix}_{suffix}.png")
        fig.savefig(p, dpi=100)
        plt.close(fig)
        out.append(p)
    fig, axes = _grid(len(rows))
    for ax, (c, r) in zip(axes, sorted(rows.items())):
        if r["measured"].get("stroke_m") is not None and r["measured"].get("main_force_N") is not None:
            ax.plot(1e3 * r["measured"]["stroke_m"], r["measured"]["main_force_N"], "-", lw=0.6, color="0.5", label="recording")
        ax.plot(1e3 * r["model"]["stroke_m"], r["model"]["main_force_N"], "-", lw=1.0, color="k", label="3-DOF model")
        ax.set_title(f"condition {c}")
        ax.set_xlabel("stroke [mm]")
        ax.set_ylabel("main strut force [N]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    p = Path(f"{path_prefix}_force_stroke.png")
    fig.savefig(p, dpi=100)
    plt.close(fig)
    out.append(p)
    return out


def loss_curves(histories: dict, path: Path) -> Path:
    """RRMS against iteration for each stage and damper; ``histories[stage] = (dampers, (iters, dampers) cost)``."""
    fig, axes = _grid(len(histories))
    for ax, (stage, (dampers, hist)) in zip(axes, histories.items()):
        for k, d in enumerate(dampers):
            ax.semilogy(np.sqrt(np.asarray(hist)[:, k]), marker=".", label=f"damper {d}")
        ax.set_title(f"{stage} stage")
        ax.set_xlabel("Levenberg-Marquardt iteration")
        ax.set_ylabel("RRMS (combined)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def sweep_figures(outputs, names, envelopes, t, sens, out_dir: Path) -> list[Path]:
    """Histograms of each output, quantile envelopes of force and stroke, sensitivity bars."""
    out_dir = Path(out_dir)
    paths = []
    fig, axes = _grid(5, 3.6, 2.6)
    for j, ax in enumerate(axes):
        ax.hist(outputs[:, j], bins=40, color="C0")
        ax.set_xlabel(names[j])
        ax.set_ylabel("samples")
    fig.savefig(out_dir / "histograms.png", dpi=100)
    plt.close(fig)
    paths.append(out_dir / "histograms.png")
    if len(envelopes):
        fig, axes = _grid(2, 5, 3)
        for k, (ax, label) in enumerate(zip(axes, ("main strut force [N]", "stroke [m]"))):
            q = np.quantile(envelopes[:, k, :], [0.01, 0.5, 0.99], axis=0)
            ax.fill_between(t, q[0], q[2], alpha=0.3, label="1-99 %")
            ax.plot(t, q[1], label="median")
            ax.set_xlabel("time from 1 mm above ground [s]")
            ax.set_ylabel(label)
            ax.legend(fontsize=7)
        fig.savefig(out_dir / "envelopes.png", dpi=100)
        plt.close(fig)
        paths.append(out_dir / "envelopes.png")
    fig, ax = plt.subplots(figsize=(6, 3.5), constrained_layout=True)
    items = sorted(sens["peak_main_force_N"].items(), key=lambda kv: abs(kv[1]))
    ax.barh([k for k, _ in items], [v for _, v in items])
    ax.set_xlabel("d log(peak main force) / d log(parameter)")
    fig.savefig(out_dir / "sensitivity.png", dpi=100)
    plt.close(fig)
    paths.append(out_dir / "sensitivity.png")
    return paths
