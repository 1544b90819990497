"""report.md: the paper's Table 4/5/6 analogues, notes on what could not be identified, figures."""

from __future__ import annotations

import math
from pathlib import Path

from ..params import IDENTIFIED

UNITS = {"air_content": "-", "liquid_bulk_modulus_Pa": "Pa", "bulk_modulus_slope": "-", "friction_rate_N_m": "N/m",
         "friction_rate_slope_N_m_Pa": "N/m/Pa", "friction_threshold_m": "m", "stick_damping_N_s_m": "N s/m",
         "discharge_coefficient": "-"}


def _g(x):
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.4g}"


def _pct(x):
    return x if isinstance(x, str) else f"{100 * x:.2f}"


def table4(dampers, sets, se, mean, std, identified):
    head = "| parameter | " + " | ".join(f"damper {d}" for d in dampers) + " | mean | std. dev. |"
    lines = [head, "|" + "---|" * (len(dampers) + 3)]
    for n in IDENTIFIED:
        cells = []
        for d in dampers:
            if n in identified.get(d, ()):
                cells.append(f"{_g(sets[d][n])} ± {_g(se[d].get(n))}")
            else:
                cells.append(f"not identified ({_g(sets[d][n])})")
        lines.append(f"| {n} [{UNITS[n]}] | " + " | ".join(cells) + f" | {_g(mean[n])} | {_g(std[n])} |")
    return "\n".join(lines)


def table5(dampers, qs, drop):
    conds = sorted({k for d in dampers for k in (drop.rrms.get(d, {}) if drop else {})})
    lines = ["| damper | quasi-static RRMS % (start %) | " + " | ".join(f"{c} RRMS % (start %)" for c in conds) + " |",
             "|" + "---|" * (2 + len(conds))]
    for d in dampers:
        q = qs.rrms.get(d, {})
        q0 = qs.rrms_start.get(d, {})
        qcell = " ".join(f"{_pct(v)} ({_pct(q0[k])})" for k, v in q.items()) or "not fitted"
        dcells = []
        for c in conds:
            v = drop.rrms.get(d, {}).get(c) if drop else None
            dcells.append(f"{_pct(v)} ({_pct(drop.rrms_start[d][c])})" if v is not None else "not recorded")
        lines.append(f"| {d} | {qcell} | " + " | ".join(dcells) + " |")
    return "\n".join(lines)


def table6(validation):
    chans = ["stroke_m", "main_force_N", "aux_force_N", "accel_m_s2"]
    lines = ["| condition | main strut stroke % | main strut force % | aux strut force % | vertical acceleration % |",
             "|---|---|---|---|---|"]
    for c, row in sorted(validation.items()):
        lines.append(f"| {c} | " + " | ".join(_pct(row[ch]) for ch in chans) + " |")
    return "\n".join(lines)


def write_report(path: Path, *, dataset, dampers, qs, drop, sets, se, mean, std, validation, notes, figures, timings,
                 nuisance=None) -> Path:
    identified = {d: tuple(qs.params.get(d, {})) + tuple((drop.params.get(d, {}) if drop else {})) for d in dampers}
    parts = [
        "# lsdjax identification report",
        "",
        f"Dataset: `{dataset.path}` ({dataset.name}){' — **SYNTHETIC data**' if dataset.synthetic else ''}. "
        f"Dampers: {', '.join(map(str, dampers))}.",
        "",
        "RRMS is the paper's eq (40) as reconstructed: sqrt(sum (model - measured)^2 / sum measured^2). "
        "Standard errors come from the Gauss-Newton (Laplace) approximation at the optimum, with the noise variance "
        "estimated from the residuals. They are statistical errors given the model: they do not include model-form "
        "bias, such as the Savitzky-Golay filtering of the strokes that drive the local damper model.",
        "",
        "## Identified parameters (Table 4 layout)",
        "",
        table4(dampers, sets, se, mean, std, identified),
        "",
        "## Damper force RRMS after (and before) optimisation (Table 5 layout)",
        "",
        table5(dampers, qs, drop) if qs is not None else "quasi-static stage not run",
        "",
        "## 3-DOF model with the mean set against the drops (Table 6 layout, legs averaged)",
        "",
        table6(validation) if validation else "validation stage not run",
        "",
        "## Transducer zero offsets (nuisances, not physics)",
        "",
        offsets_table(nuisance),
        "",
        "## Main-force transducer gains (nuisances, not physics)",
        "",
        gains_table(nuisance),
        "",
        "## Notes",
        "",
        *[f"- {n}" for n in notes],
        "",
        "## Figures",
        "",
        *[f"![{Path(f).stem}]({Path(f).name})" for f in figures],
        "",
        "## Timings",
        "",
        *[f"- {k}: {v:.1f} s" for k, v in timings.items()],
        "",
    ]
    Path(path).write_text("\n".join(parts))
    return Path(path)


def offsets_table(nuisance) -> str:
    """The free-fall zero offsets subtracted before the fit, one row per series (``*`` beyond 3 SE)."""
    if nuisance is None or nuisance.get("offsets") is None:
        return "not estimated (offsets=False): the recordings are taken as zeroed."
    rows = ["Each drop series' mean over its free fall (true stroke and forces 0, acceleration -g), "
            "subtracted before the stages; standard errors under the channel's noise model.", "",
            "| test | channel | leg | offset | standard error | free-fall samples |", "|---|---|---|---|---|---|"]
    for o in nuisance["offsets"]:
        mark = "*" if o.significant else ""
        rows.append(f"| {o.test} | {o.channel} | {'body' if o.leg is None else o.leg} | {mark}{o.value:.4g}{mark} "
                    f"| {o.std_error:.2g} | {o.n_samples} |")
    if not nuisance["offsets"]:
        rows.append("| (no drop has a free fall long enough) | | | | | |")
    return "\n".join(rows)


def gains_table(nuisance) -> str:
    """The main-force gains the drop stage profiled and divided out, one row per leg (``*`` beyond 3 SE from 1)."""
    if nuisance is None or nuisance.get("gains") is None:
        return ("not estimated (gains=False, or no drop stage): the main-force transducers are taken as calibrated. "
                "The aux-strut force gains are never estimated by the fit.")
    rows = ["Each leg's main-force gain (measured = gain x true, shared by its drops), profiled out of the drop stage "
            "against the local damper model and divided out before the validation; its standard error includes the "
            "discharge coefficient's uncertainty. The aux-strut force gains are not estimated by the fit (the local model "
            "does not predict the aux force; lsdjax.diagnose estimates them).", "",
            "| channel | leg | gain | standard error | drops |", "|---|---|---|---|---|"]
    if not nuisance["gains"]:
        rows.append("| (no leg's discharge coefficient was identified) | | | | |")
    for g in nuisance["gains"]:
        mark = "*" if g.significant else ""
        rows.append(f"| {g.channel} | {g.leg} | {mark}{g.value:.4f}{mark} | {g.std_error:.2g} | {', '.join(g.tests)} |")
    return "\n".join(rows)
