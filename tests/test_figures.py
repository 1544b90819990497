"""Tests of every figure the tool writes: units on the axes, stroke in mm, residual panels.

Each figure is built from small synthetic arrays (no simulation, Agg canvas) and read back
through matplotlib's objects: every axis of every axes that holds data has a label with its
unit in brackets or parentheses (a categorical axis a non-empty label; an axis shared with a
labelled one may stay blank), stroke is plotted as 1000 x the input in m on an axis that says
mm, and every overlay has a residual axes under it, sharing its x axis, whose lines are
measured - model.
"""

from __future__ import annotations

import re
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.category import StrCategoryFormatter
from matplotlib.ticker import FixedFormatter

from lsdjax import plots
from lsdjax.diagnose import _figures as F
from lsdjax.diagnose import _locate as L

UNIT = re.compile(r"\[[^\]]+\]|\([^)]+\)")
RNG = np.random.default_rng(3)


# --------------------------------------------------------------------------
# readers of a figure
# --------------------------------------------------------------------------


def _has_data(ax) -> bool:
    return bool(ax.lines or ax.images or ax.collections or ax.patches)


def _categorical(axis) -> bool:
    return isinstance(axis.get_major_formatter(), (FixedFormatter, StrCategoryFormatter))


def check_labels(fig) -> int:
    """Assert the label rules on every visible data axes of ``fig`` (colour bars aside); returns
    how many axes were checked."""
    checked = 0
    for ax in fig.axes:
        if not ax.get_visible() or not _has_data(ax) or hasattr(ax, "_colorbar"):
            continue
        checked += 1
        for name, axis, shared in (("x", ax.xaxis, ax.get_shared_x_axes()), ("y", ax.yaxis, ax.get_shared_y_axes())):
            label = axis.get_label_text()
            if not label:
                sibs = [o for o in shared.get_siblings(ax) if o is not ax and o.get_visible()]
                assert any(getattr(o, f"{name}axis").get_label_text() for o in sibs), (
                    f"{ax.get_title()!r}: unlabelled {name} axis shared with no labelled one"
                )
                continue
            if not _categorical(axis):
                assert UNIT.search(label), f"{ax.get_title()!r}: {name} label {label!r} has no unit"
    return checked


def lines(ax, gid):
    return [ln for ln in ax.lines if ln.get_gid() == gid]


def overlay_pairs(fig):
    """The (overlay, residual) axes pairs of ``fig``; asserts each residual axes shares the overlay's
    x axis and lies under it (by the grid positions, before any layout)."""
    pairs = []
    for ax in fig.axes:
        if ax.get_label() != "overlay":
            continue
        below = [b for b in fig.axes if b.get_label() == "residual" and ax.get_shared_x_axes().joined(ax, b)]
        assert len(below) == 1, "an overlay without exactly one residual axes under it"
        res = below[0]
        assert res.get_position().y1 <= ax.get_position().y0 + 1e-9, "the residual axes is not under its overlay"
        pairs.append((ax, res))
    return pairs


def check_residuals(ax, res):
    """The residual lines are the recording minus each model line, point by point, against the
    recording's x; no residual line without a recording.  Returns the number of residual lines."""
    meas, models, resid = lines(ax, "measured"), lines(ax, "model"), lines(res, "residual")
    assert models, "an overlay without a model line"
    if not meas:
        assert not resid
        return 0
    assert len(resid) == len(models)
    for m, r in zip(models, resid):
        np.testing.assert_allclose(r.get_ydata(), meas[0].get_ydata() - m.get_ydata(), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(r.get_xdata(), meas[0].get_xdata())
    return len(resid)


# --------------------------------------------------------------------------
# synthetic inputs
# --------------------------------------------------------------------------

T = np.linspace(0.0, 0.5, 400)


def drop_signals(cond: int) -> dict:
    s = 0.02 * cond * np.clip(np.sin(np.pi * (T - 0.1) / 0.4), 0.0, None)
    return {"time_s": T, "stroke_m": s, "main_force_N": -1.2e5 * s, "aux_force_N": 0.9e5 * s,
            "accel_m_s2": -9.81 + 400.0 * s}


def noisy(x, scale):
    return x + scale * RNG.standard_normal(np.shape(x))


# --------------------------------------------------------------------------
# lsdjax.plots
# --------------------------------------------------------------------------


def test_drop_overview_units_and_stroke_in_mm(tmp_path):
    drops = {1: drop_signals(1), 2: drop_signals(2)}
    qs = {"stroke_m": np.linspace(0.0, 0.038, 50), "damper_force_N": np.linspace(0.0, 3.0e3, 50)}
    fig = plots.build_drop_overview(drops, qs)
    assert check_labels(fig) == 5
    stroke_ax, qs_ax = fig.axes[2], fig.axes[4]
    assert "[mm]" in stroke_ax.get_ylabel() and "[mm]" in qs_ax.get_xlabel()
    np.testing.assert_allclose(stroke_ax.lines[1].get_ydata(), 1e3 * drops[2]["stroke_m"])
    np.testing.assert_allclose(qs_ax.lines[0].get_xdata(), 1e3 * qs["stroke_m"])
    assert plots.drop_overview(drops, qs, tmp_path / "o.png").stat().st_size > 0


def test_qs_overlays_residual_is_measured_minus_model(tmp_path):
    s = np.linspace(0.0, 0.038, 120)
    curves = {d: (s, noisy(-4.0e4 * s, 20.0), -4.1e4 * s) for d in (1, 2, 3)}
    fig = plots.build_qs_overlays(curves)
    pairs = overlay_pairs(fig)
    assert len(pairs) == 3
    assert check_labels(fig) == 6
    for (ax, res), (s_, meas, model) in zip(pairs, (curves[d] for d in (1, 2, 3))):
        assert check_residuals(ax, res) == 1
        np.testing.assert_allclose(lines(ax, "measured")[0].get_xdata(), 1e3 * s_)
        assert "[mm]" in res.get_xlabel() and "[N]" in res.get_ylabel()
        # plotted compression up: the residual is (-measured) - (-model)
        np.testing.assert_allclose(lines(res, "residual")[0].get_ydata(), -(meas - model))
    assert plots.qs_overlays(curves, tmp_path / "q.png").stat().st_size > 0


def test_local_overlays_residual_is_measured_minus_model(tmp_path):
    d1 = drop_signals(1)
    curves = {(1, 1): (T, noisy(d1["main_force_N"], 30.0), 0.98 * d1["main_force_N"]),
              (2, 1): (T, noisy(d1["main_force_N"], 30.0), 1.02 * d1["main_force_N"])}
    fig = plots.build_local_overlays(curves)
    pairs = overlay_pairs(fig)
    assert len(pairs) == 2 and check_labels(fig) == 4
    for (ax, res), key in zip(pairs, sorted(curves)):
        t, meas, model = curves[key]
        assert check_residuals(ax, res) == 1
        np.testing.assert_allclose(lines(res, "residual")[0].get_ydata(), meas - model)
        assert res.get_xlabel() == "time [s]" and "[N]" in ax.get_ylabel()
    assert plots.local_overlays(curves, tmp_path / "l.png").stat().st_size > 0


def test_validation_overlays_units_residuals_and_unrecorded_channel(tmp_path):
    rows = {}
    for c in (1, 2):
        d = drop_signals(c)
        model = {k: 0.97 * d[k] for k in ("stroke_m", "main_force_N", "aux_force_N", "accel_m_s2")}
        meas = {k: noisy(d[k], 1e-3 * np.max(np.abs(d[k]))) for k in model}
        if c == 2:
            meas["aux_force_N"] = None  # not recorded in condition 2
        rows[c] = {"t": T, "measured": meas, "model": model}
    figs = plots.build_validation_overlays(rows)
    assert list(figs) == ["force", "force_stroke", "aux", "accel"]
    for key, fig in figs.items():
        pairs = overlay_pairs(fig)
        assert len(pairs) == 2
        check_labels(fig)
        n_res = [check_residuals(ax, res) for ax, res in pairs]
        assert n_res == ([1, 0] if key == "aux" else [1, 1])
    ax, res = overlay_pairs(figs["force_stroke"])[0]
    r = rows[1]
    assert "[mm]" in res.get_xlabel()
    np.testing.assert_allclose(lines(ax, "measured")[0].get_xdata(), 1e3 * r["measured"]["stroke_m"])
    np.testing.assert_allclose(lines(ax, "model")[0].get_xdata(), 1e3 * r["model"]["stroke_m"])
    np.testing.assert_allclose(lines(res, "residual")[0].get_ydata(),
                               r["measured"]["main_force_N"] - r["model"]["main_force_N"])
    ax, res = overlay_pairs(figs["accel"])[1]
    np.testing.assert_allclose(lines(res, "residual")[0].get_ydata(),
                               rows[2]["measured"]["accel_m_s2"] - rows[2]["model"]["accel_m_s2"])
    assert "[m/s$^2$]" in ax.get_ylabel()
    paths = plots.validation_overlays(rows, tmp_path / "v")
    assert [p.name for p in paths] == ["v_force.png", "v_force_stroke.png", "v_aux.png", "v_accel.png"]
    assert all(p.stat().st_size > 0 for p in paths)


def test_loss_curves_labels(tmp_path):
    hist = {"quasi_static": ([1, 2], np.array([[0.04, 0.05], [0.01, 0.02], [0.005, 0.01]])),
            "drop": ([1], np.array([[0.09], [0.03]]))}
    fig = plots.build_loss_curves(hist)
    assert check_labels(fig) == 2
    np.testing.assert_allclose(fig.axes[0].lines[1].get_ydata(), np.sqrt(hist["quasi_static"][1][:, 1]))
    assert plots.loss_curves(hist, tmp_path / "c.png").stat().st_size > 0


def test_sweep_figures_units_and_lengths_in_mm(tmp_path):
    names = ("peak_main_force_N", "peak_aux_force_N", "max_stroke_m", "peak_accel_m_s2", "rebound_m", "cavitation")
    n = 200
    outputs = np.column_stack([1e4 + RNG.random(n), 8e3 + RNG.random(n), 0.03 + 0.005 * RNG.random(n),
                               30.0 + RNG.random(n), 0.002 * RNG.random(n), np.zeros(n)])
    t = np.linspace(0.0, 0.3, 60)
    env = np.stack([np.stack([-1e4 * np.sin(np.pi * t / 0.3) * (1 + 0.1 * k), 0.03 * np.sin(np.pi * t / 0.3) * (1 + 0.1 * k)])
                    for k in range(5)])
    sens = {"peak_main_force_N": {"discharge_coefficient": -1.1, "air_content": 0.2}}
    figs = plots.build_sweep_figures(outputs, names, env, t, sens)
    assert list(figs) == ["histograms", "envelopes", "sensitivity"]
    for fig in figs.values():
        check_labels(fig)
    hist_stroke = figs["histograms"].axes[2]
    assert hist_stroke.get_xlabel() == "max stroke [mm]"
    edges = [p.get_x() for p in hist_stroke.patches]
    assert min(edges) == pytest.approx(1e3 * outputs[:, 2].min())
    env_stroke = figs["envelopes"].axes[1]
    assert "[mm]" in env_stroke.get_ylabel()
    np.testing.assert_allclose(env_stroke.lines[0].get_ydata(), 1e3 * np.quantile(env[:, 1, :], 0.5, axis=0))
    paths = plots.sweep_figures(outputs, names, env, t, sens, tmp_path)
    assert [p.name for p in paths] == ["histograms.png", "envelopes.png", "sensitivity.png"]


def test_quantity_reads_units_from_names():
    assert plots.quantity("stroke_m") == ("stroke", "mm", 1e3)
    assert plots.quantity("max_stroke_m") == ("max stroke", "mm", 1e3)
    assert plots.quantity("peak_accel_m_s2") == ("peak accel", "m/s$^2$", 1.0)
    assert plots.quantity("velocity_m_s") == ("velocity", "m/s", 1.0)
    assert plots.quantity("cavitation") == ("cavitation", "-", 1.0)


# --------------------------------------------------------------------------
# diagnosis figures
# --------------------------------------------------------------------------

FS = 800.0
TD = np.arange(0.0, 0.5, 1.0 / FS)
NOISE = {"stroke_m": 5e-5, "main_force_N": 10.0, "aux_force_N": 10.0, "accel_m_s2": 0.5}


def diag_residuals(shift: float) -> list:
    """Residuals of two drops, legs 1 and 2 and the body, the model off by ``shift`` (relative) plus a
    25 Hz wiggle in the acceleration."""
    out = []
    for c in (1, 2):
        s = 0.02 * c * np.clip(np.sin(np.pi * (TD - 0.1) / 0.3), 0.0, None)
        sig = {"stroke_m": s, "main_force_N": -1.2e5 * s, "aux_force_N": 0.9e5 * s, "accel_m_s2": -9.81 + 400.0 * s}
        for ch, x in sig.items():
            for dm in ((None,) if ch == "accel_m_s2" else (1, 2)):
                meas = noisy(x, NOISE[ch])
                if ch == "accel_m_s2":
                    meas = meas + 3.0 * np.sin(2 * np.pi * 25.0 * TD)
                out.append(L.ChannelResidual(test=f"drop-c{c}", kind="drop", condition=c, damper=dm, channel=ch,
                                             time_s=TD, measured=meas, model=(1.0 - shift) * x))
    return out


@pytest.fixture(scope="module")
def residuals():
    return diag_residuals(0.02), diag_residuals(0.0)


def test_mismatch_map_labels(residuals, tmp_path):
    before, _ = residuals
    loc = L.locate(before)
    fig = F.build_mismatch_map(loc)
    assert check_labels(fig) == 2
    cbar = [ax for ax in fig.axes if hasattr(ax, "_colorbar")]
    assert len(cbar) == 1 and "[-]" in cbar[0].get_ylabel()
    assert L.mismatch_map_figure(loc, tmp_path / "m.png").stat().st_size > 0


def test_spectra_units_and_stroke_asd_in_mm(residuals, tmp_path):
    before, after = residuals
    fig = F.build_spectra(before, after, labels=("paper's model", "with x"))
    assert check_labels(fig) == 4
    stroke_ax = next(ax for ax in fig.axes if "stroke_m" in ax.get_title())
    assert "mm/" in stroke_ax.get_ylabel()
    rs = [r for r in before if r.channel == "stroke_m"]
    f, p0 = L.residual_spectrum(rs[0].residual, FS)
    acc = [np.interp(f, *L.residual_spectrum(r.residual, FS)) for r in rs]
    m = f > 0
    np.testing.assert_allclose(stroke_ax.lines[0].get_ydata(), 1e3 * np.sqrt(np.mean(acc, axis=0))[m])
    assert L.spectra_figure(before, after, tmp_path / "s.png").stat().st_size > 0


def test_diagnosis_overlays_have_residual_panels_in_plotted_units(residuals, tmp_path):
    before, after = residuals
    diag = SimpleNamespace(residuals_before=before, residuals_after=after, finding="body_flexibility")
    fig = F.build_overlays(diag)
    pairs = overlay_pairs(fig)
    assert len(pairs) == 8  # 2 conditions x 4 channels
    assert check_labels(fig) == 16
    assert all(check_residuals(ax, res) == 2 for ax, res in pairs)
    by_key = {(r.condition, r.damper, r.channel): r for r in before}
    after_key = {(r.condition, r.damper, r.channel): r for r in after}
    stroke = [(ax, res) for ax, res in pairs if ax.get_ylabel().startswith("stroke")]
    assert len(stroke) == 2
    ax, res = stroke[0]
    r, ra = by_key[(1, 1, "stroke_m")], after_key[(1, 1, "stroke_m")]
    assert ax.get_ylabel() == "stroke [mm]" and res.get_ylabel() == "measured - model\n[mm]"
    np.testing.assert_allclose(lines(ax, "measured")[0].get_ydata(), 1e3 * r.measured)
    np.testing.assert_allclose(lines(res, "residual")[0].get_ydata(), 1e3 * (r.measured - r.model))
    np.testing.assert_allclose(lines(res, "residual")[1].get_ydata(), 1e3 * (r.measured - ra.model))
    assert res.get_xlabel() == "time [s]"
    # without a finding: one model, one residual line per panel
    fig = F.build_overlays(SimpleNamespace(residuals_before=before, residuals_after=[], finding="none"))
    assert all(check_residuals(ax, res) == 1 for ax, res in overlay_pairs(fig))
    assert F.overlay_figure(diag, tmp_path / "ov.png").stat().st_size > 0
