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
