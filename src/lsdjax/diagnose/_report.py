"""``report.md``, ``diagnosis.toml`` and figures of a diagnosis (written atomically; the figures are drawn
by :mod:`._figures`)."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np

from .. import __version__
from ..catalogue import CATALOGUE
from ..params import save_parameter_set
from ..physics.discovered_term import PLACES
from . import _locate as L
from ._figures import overlay_figure
from ._beyond import HELDOUT_MIN_GAIN as BEYOND_MIN_GAIN
from ._select import BIC_THRESHOLD

CH_LABEL = {"stroke_m": "stroke", "main_force_N": "main force", "aux_force_N": "aux force", "accel_m_s2": "acceleration"}


def _extensions(effects) -> str:
    """``" (X only with Y, ...)"`` for the tested candidates that extend another (never screened alone)."""
    ext = [f"{e} only with {CATALOGUE[e].extends}" for e in effects if CATALOGUE[e].extends]
    return f" ({', '.join(ext)})" if ext else ""


def criterion_line(baseline, w, combination, n: int) -> str:
    """The report's criterion sentence for the finding ``w`` (a score): against the paper's model, and
    for a pair also against its first effect alone (the pair stage's reference, whose delta BIC
    the pair's score holds)."""
    total = w.chi2 - baseline.chi2 + (w.k - baseline.k) * math.log(n)
    head = f"* criterion: delta BIC {total:.0f} against the paper's model"
    if combination and any(w is s for s in combination):
        head += f", {w.delta_bic:.0f} against {combination[0].label} alone"
    return head + f" (chi2/N {baseline.chi2 / n:.3f} -> {w.chi2 / n:.3f});"


def partial_line(e: dict, finding: str) -> str:
    """The report's warning for a partial finding (:attr:`Diagnosis.partial`)."""
    frac = e["explained_fraction"]
    share = f"{100 * frac:.0f} %" if np.isfinite(frac) else "an unknown share"
    rest = ("most of what is missing is something else, outside the catalogue or in a form its families cannot reach"
            if not frac >= 0.5 else
            "the rest is something else as well, or a form of this effect its family cannot reach exactly")
    return (f"**A partial finding**: with {finding} the model still leaves chi2/N {e['chi2_per_sample_after']:.3g} "
            f"(the paper's model {e['chi2_per_sample_before']:.3g}; 1 is the noise). It explains {share} of the mismatch "
            f"above the noise; {rest}: read the located mismatch after modelling it, and the candidates that spoil "
            "channels, before taking it as the whole explanation.")


def _finite(x, default="inf"):
    return float(x) if np.isfinite(x) else default


def word(note) -> str:
    """The report's sentence for one of the loop's notes (:class:`._run.Note`: its kind and numbers)."""
    v = note.values
    k = note.kind
    if k == "said":
        return v["text"]
    if k == "baseline_given":
        return "baseline damper parameters given (--baseline), not identified from this dataset."
    if k == "baseline_qs_replaced":
        return (f"the --baseline sets' quasi-static parameters were replaced by this campaign's own refit of the "
                f"paper's model, the carried quasi-static tests' reference (their chi2/N there {v['given']:.4g} -> "
                f"{v['own']:.4g}; the discharge coefficients kept).")
    if k == "cd_scale":
        return f"all members start from the common discharge-coefficient scale {v['cd_scale']:.4f} (a batched scan of the baseline)."
    if k == "scan":
        return "one-parameter candidates start from a batched scan of their parameter: " + "; ".join(
            f"{e}.{par} = {x:.3g} (chi2 {c0:.0f} -> {c:.0f})" for e, par, x, c0, c in v["entries"]) + "."
    if k == "design":
        return ("multi-parameter candidates start from the best of a batched global stage (a Halton design over their "
                "ranges and their own physical starts; " + ", ".join(f"{e} {n} points" for e, n in v["points"].items()) + "): "
                + "; ".join(f"{e} at " + ", ".join(f"{p} {x:.3g}" for p, x in vals.items()) + f" (chi2 {c0:.0f} -> {c:.0f})"
                            for e, vals, c0, c in v["entries"]) + ".")
    if k == "reexamined":
        return (f"{v['winner']} leaves chi2/N {v['reduced_chi2']:.2f}: {v['label']}, whose signature the located mismatch "
                "showed but whose screening fit ended at neutral, is tried with it again from its physical start.")
    if k == "matched_not_fitted":
        where = "sits at its neutral value" if v["negligible"] else f"does not pass the criterion (delta BIC {v['delta_bic']:.0f})"
        return (f"{v['label']}: the located mismatch matches its signature and started its fit, but its best fit "
                f"({', '.join(f'{k} {x:.3g}' for k, x in v['values'].items())}) {where}: not converged to a non-neutral "
                "optimum, or its family cannot fit this mismatch.")
    if k == "pair":
        return (f"one effect was not enough (chi2/N {v['reduced_chi2']:.2f} with {v['single']}); {v['pair']} "
                f"lowers the criterion by a further {-v['delta_bic']:.0f}.")
    if k == "gains_not_identifiable":
        return ("the drops carry no body acceleration, so a force transducer's gain cannot be told from the damper's own "
                "parameters: gains are not estimated (the forces are taken as calibrated); offsets still are.")
    if k == "pair_negligible":
        return (f"{v['pair']} lowers the criterion by {-v['delta_bic']:.0f}, but {', '.join(v['small'])} sits at a physically "
                "negligible size (the catalogue's stated smallest size that matters): not named.")
    if k == "spoils":
        worse = ", ".join(f"{CH_LABEL.get(ch, ch)} chi2 {v['before'][ch]:.0f} -> {v['after'][ch]:.0f}" for ch in v["channels"])
        return (f"{v['label']} lowers the criterion by {-v['delta_bic']:.0f} but leaves channels worse than the model it is "
                f"added to did, beyond their noise ({worse}): a physical effect that spoils them is not the "
                "explanation; ranked below those that do not, not named.")
    if k == "pair_tentative":
        words = ", ".join(f"{key} {100 * g:.1f} %" for key, g in (v.get("gains") or {}).items())
        return (f"{v['pair']} lowers the criterion by a further {-v['delta_bic']:.0f} (chi2/N {v['reduced_chi2']:.2f} -> "
                f"{v['pair_reduced_chi2']:.2f}{'; held-out gains ' + words if words else ''}), but the pair still leaves chi2/N "
                f"above {v['limit']:g}: its second effect may stand in for the form error of {v['single']} rather than be "
                "missing physics, so it is a tentative second effect, not named.")
    if k == "pair_not_reproducible":
        words = ", ".join(f"{key} {100 * g:.1f} %" for key, g in v["gains"].items())
        return (f"{v['pair']} lowers the criterion by {-v['delta_bic']:.0f} in-sample but does not predict the other drop "
                f"condition better than the single effect (held-out gains {words or 'not computed'}): not named.")
    if k == "polished":
        return (f"polished with each damper's discharge coefficient free relative to damper {v['damper']}'s: "
                f"chi2/N {v['before']:.4f} -> {v['after']:.4f}; the values, errors and damper sets below are the "
                "polished fit's.")
    if k == "polish_no_gain":
        return "the polishing fit (each damper's Cd free) did not lower the chi-square; the screening fit stands."
    if k == "standard_errors":
        if v.get("propagated"):
            return (f"standard errors scaled by the winner's reduced chi-square {v['reduced_chi2']:.3f}, with the baseline damper "
                    f"sets' own errors propagated ({v['propagated']} parameters"
                    + (", with their correlation within each damper" if v.get("correlated") else ", taken as independent")
                    + "; the discharge coefficients re-estimated, parameters known to worse than half their value left out).")
        return (f"standard errors scaled by the winner's reduced chi-square {v['reduced_chi2']:.3f}; statistical only, and "
                "conditional on the baseline damper sets (whose own errors they do not carry: identified here, or given "
                "without errors).")
    if k == "units_disagree":
        def unit(key):
            c, leg = key
            return f"c{c}" if leg is None else f"c{c} d{leg}"

        def row_text(name, row):
            fits = ", ".join(f"{x:.5g} +- {e:.2g} ({unit(u)})" for u, x, e in zip(row["units"], row["values"], row["errors"]))
            left = (f"; left out at a bound: {', '.join(unit(u) for u in row['left_out'])}" if row.get("left_out") else "")
            return f"{name}: {fits}{left}; scale factor {row['factor']:.2f} over {len(row['units'])} fits"

        by_leg = any(u[1] is not None for row in v["widened"].values() for u in row["units"])
        parts = "; ".join(row_text(name, row) for name, row in v["widened"].items())
        return (("fitted on each drop condition and damper alone (c: condition, d: damper)" if by_leg else
                 "fitted on each drop condition alone")
                + ", the effect's parameters disagree beyond their errors (" + parts
                + "): the tests do not share something the errors leave out (drift slower than the free fall, a "
                "model-form difference that depends on the drop height or the damper), so those errors are widened "
                "by the scale factor.")
    if k == "finding_reexamined":
        return (f"{v['finding']} re-examined beside the term found beyond the catalogue: chi2/N {v['chi2_per_sample_with']:.4f} "
                f"with both ({', '.join(v.get('terms_with', []))}), {v['chi2_per_sample_alone']:.4f} with the term alone on the "
                f"paper's model ({', '.join(v.get('terms_alone', [])) or 'no term'})"
                + ("" if v["alone_significant"] else "; not significant there") + ".")
    if k == "refitted_with_term":
        return ("the finding's values and standard errors below are those refitted jointly with the term found beyond the "
                "catalogue (the improved model's): " + ", ".join(f"{key} {x:.5g}" for key, x in v["values"].items()) + ".")
    if k == "withdrawn":
        return (f"{v['finding']} withdrawn: beside the term at the {v['place'].replace('_', ' ')} it changes the criterion by "
                f"{v['delta_bic']:+.0f}, not below -{BIC_THRESHOLD:g}; the term alone explains what it was named for.")
    if k == "discovered":
        return ("beyond the catalogue, " if v["significant"] else "beyond the catalogue, nothing significant; ") + v["text"] + "."
    if k == "carried_exact":
        return (f"{v['candidate']}'s quasi-static parameters refitted at its value {v['value']:.5g}: quasi-static chi2/N "
                f"{v['chi2_per_sample']:.4f} (the interpolated path's {v['path_chi2_per_sample']:.4f}).")
    if k == "quasi_static_check":
        how = "which the fits counted (carried along)" if v["carried"] else "which the candidates were not fitted to"
        if v["after"] is None:
            return (f"the quasi-static tests, {how}: chi2/N {v['before']:.4f} (paper's model); with "
                    f"{', '.join(v['effects'])} the reduced quasi-static model did not integrate (no prediction).")
        return (f"the quasi-static tests, {how}: chi2/N {v['before']:.4f} (paper's model) -> {v['after']:.4f} "
                f"(with {', '.join(v['effects'])}).")
    raise ValueError(f"a note of unknown kind {k!r} from stage {note.stage!r}")


def ranking_rows(diag) -> list[dict]:
    rows = []
    for s in diag.ranking:
        row = {"label": s.label, "k": s.k, "chi2_per_sample": s.chi2 / diag.n_residuals,
               "chi2_per_sample_by_channel": {ch: s.chi2_channels[ch] / max(diag.n_channel.get(ch, 1), 1) for ch in s.chi2_channels},
               "delta_chi2": _finite(s.delta_chi2),
               "delta_bic": _finite(s.delta_bic), "significant": s.significant, "failed": s.failed, "converged": s.converged,
               "parameters": {k: float(v) for k, v in s.values.items()}}
        for key, g in s.heldout_gain.items():
            if np.isfinite(g):
                row[f"heldout_gain_{key.replace('->', '_to_')}"] = float(g)
                per_ch = diag.heldout_by_channel.get(key, {}).get(s.label)
                if per_ch:
                    row[f"heldout_by_channel_{key.replace('->', '_to_')}"] = {ch: float(x) for ch, x in per_ch.items()}
        if s.spoils:
            row["spoils_channels"] = list(s.spoils)
        if s.failed:
            row["status"] = "failed to integrate or converge"
        rows.append(row)
    return rows


def toml_document(diag, data_dir, effects) -> dict:
    doc = {
        "format": "lsd-diagnosis/1",
        "generator": f"lsdjax.diagnose {__version__}",
        "dataset": str(data_dir),
        "effects_tested": list(effects),
        "finding": diag.finding,
        "n_residuals": diag.n_residuals,
        "ranking": ranking_rows(diag),
        "located": {"findings": list(diag.located_before.findings), **diag.located_before.to_dict()},
        "rrms_before": {f"c{c}": row for c, row in diag.rrms_before.items()},
        "failed": list(diag.failed),
        "nuisances": {"description": diag.nuisance_model, **{k: list(v) for k, v in diag.nuisances.items()}},
        "noise": dict(diag.noise),
        "timings_s": {k: float(v) for k, v in diag.timings.items()},
        "notes": [str(x) for x in diag.notes],
    }
    if diag.explained:
        doc["explained"] = dict(diag.explained)
    if diag.withdrawn:
        doc["withdrawn"] = dict(diag.withdrawn)
    if getattr(diag, "tentative", None) is not None:
        t = diag.tentative
        doc["tentative"] = {"pair": t["pair"], "chi2_per_sample_single": float(t["reduced_chi2"]),
                            "chi2_per_sample_pair": float(t["pair_reduced_chi2"]), "delta_bic": float(t["delta_bic"])}
    if diag.unexplained is not None:
        doc["unexplained"] = diag.unexplained.to_dict()
        if diag.rrms_discovered:
            doc["unexplained"]["rrms_after"] = {f"c{c}": row for c, row in diag.rrms_discovered.items()}
    if diag.finding != "none":
        doc["model"] = {
            "effect": diag.finding,
            "parameters": {k: float(v) for k, v in diag.winner_values.items()},
            "std_error": {k: float(v) for k, v in diag.winner_std_error.items()},
            "dampers": {str(d): {k: float(v) for k, v in vals.items()} for d, vals in diag.damper_sets.items()},
        }
        doc["rrms_after"] = {f"c{c}": row for c, row in diag.rrms_after.items()}
        if diag.quasi_static_check:
            # TOML has no null: a prediction that did not integrate is an absent chi2_per_sample_after
            doc["quasi_static_check"] = {k: v for k, v in diag.quasi_static_check.items() if v is not None}
        if diag.combination:
            doc["pairs"] = [{"label": s.label, "k": s.k, "chi2_per_sample": s.chi2 / diag.n_residuals,
                             "delta_bic_vs_single": _finite(s.delta_bic)} for s in diag.combination]
        if diag.located_after is not None:
            doc["located_after"] = {"findings": list(diag.located_after.findings)}
    return _clean(doc)


def _clean(x):
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items() if v is not None}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x if v is not None]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else ("inf" if float(x) > 0 else "-inf" if float(x) < 0 else "nan")
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _atomic_write(path: Path, text: str | bytes):
    tmp = path.with_name(path.name + ".tmp")
    (tmp.write_bytes if isinstance(text, bytes) else tmp.write_text)(text)
    os.replace(tmp, path)


def _table6(before: dict, after: dict) -> list[str]:
    lines = ["| condition | channel | RRMS before | RRMS after |", "|---|---|---|---|"]
    for c, row in sorted(before.items()):
        for ch, v in row.items():
            a = after.get(c, {}).get(ch)
            lines.append(f"| {c} | {CH_LABEL[ch]} | {100 * v:.2f} % | " + (f"{100 * a:.2f} %" if a is not None else "-") + " |")
    return lines


def finding_lines(diag) -> list[str]:
    """The report's "Finding" section of ``diag`` (a :class:`._run.Diagnosis`): the answer, whether it is
    partial, its criterion and held-out tests (a pair's against its first effect alone), the chi-square
    it removes per channel, its signature, the quasi-static check, its parameters and damper sets."""
    n = diag.n_residuals
    lines = ["## Finding", ""]
    if diag.finding == "none" and diag.withdrawn:
        w = diag.withdrawn
        lines += [f"**No catalogue effect**: the catalogue's search named {w['finding']}, but the term found beyond the "
                  f"catalogue at {PLACES[w['place']].title} explains the recordings without it: beside the term, "
                  f"{w['finding']} changes the information criterion by {w['delta_bic']:+.0f} (it must lower it by more than "
                  f"{BIC_THRESHOLD:.0f}), so it is withdrawn (see \"Beyond the catalogue\").", ""]
    elif diag.finding == "none":
        lines += ["**No missing physics found**: no candidate lowers the information criterion by more than the threshold "
                  "and improves the held-out prediction both ways.", ""]
    else:
        pool = list(diag.ranking) + list(diag.combination or [])
        w = next((s for s in pool if s.label == diag.finding), None)
        lines += [f"**{diag.finding}**" + (f" ({CATALOGUE[diag.finding].title})" if diag.finding in CATALOGUE else ""), ""]
        if diag.partial:
            lines += [partial_line(diag.explained, diag.finding), ""]
        t = getattr(diag, "tentative", None)
        if t is not None:
            lines += [f"**A tentative second effect**: {t['pair']} lowers chi2/N from {t['reduced_chi2']:.3g} to "
                      f"{t['pair_reduced_chi2']:.3g} and predicts the other drop condition, but the pair still leaves chi2/N "
                      f"above {t['limit']:g}: the second effect may stand in for the form error of {t['single']}; "
                      "it is not named.", ""]
        if w is not None:
            lines.append(criterion_line(diag.ranking[0], w, diag.combination, n))
            single = diag.combination[0] if diag.combination and any(w is s for s in diag.combination) else None
            if single is not None:  # a pair: its held-out test against its first effect alone, then that one's own
                w1 = next((s for s in diag.ranking if s.label == single.label), single)
                for key, g in w.heldout_gain.items():
                    lines.append(f"* held-out: fitted on {key.split('->')[0]}, {w.label} predicts {key.split('->')[1]} with "
                                 f"{100 * g:.1f} % less chi-square than {single.label} alone;")
            else:
                w1 = w
            for key, g in w1.heldout_gain.items():
                per_ch = diag.heldout_by_channel.get(key, {}).get(w1.label, {})
                detail = (" (" + ", ".join(f"{CH_LABEL[ch]} {100 * x:.0f} %" for ch, x in per_ch.items()) + ")") if per_ch else ""
                lines.append(f"* held-out: fitted on {key.split('->')[0]}, {w1.label} predicts {key.split('->')[1]} with "
                             f"{100 * g:.1f} % less chi-square than the paper's model{detail};")
            per = ", ".join(f"{CH_LABEL[ch]} {100 * (1 - w.chi2_channels[ch] / max(diag.ranking[0].chi2_channels[ch], 1e-300)):.0f} %"
                            for ch in w.chi2_channels)
            lines.append(f"* chi-square removed per channel: {per};")
        for name in diag.finding.split("+"):
            if name in CATALOGUE:
                lines.append(f"* documented signature of {name}: {CATALOGUE[name].signature}.")
        q = diag.quasi_static_check
        if q and q.get("chi2_per_sample_after") is None:
            lines.append(f"* quasi-static tests ({q['n_samples']} samples): chi2/N {q['chi2_per_sample_before']:.4f} with the "
                         f"paper's model and the baseline sets; with {', '.join(q['effects'])} the reduced quasi-static model "
                         "did not integrate, so the effect's prediction of them is not known.")
        elif q and q.get("carried"):
            lines.append(f"* quasi-static tests (carried along: their parameters refitted with {', '.join(q['carried'])}; "
                         f"{q['n_samples']} samples): chi2/N {q['chi2_per_sample_before']:.4f} with the paper's model and the "
                         f"baseline sets, {q['chi2_per_sample_after']:.4f} with {', '.join(q['effects'])} and the re-identified sets.")
        elif q:
            lines.append(f"* quasi-static tests (not fitted; {q['n_samples']} samples): chi2/N {q['chi2_per_sample_before']:.4f} with the "
                         f"paper's model and the baseline sets, {q['chi2_per_sample_after']:.4f} with {', '.join(q['effects'])} and the "
                         "improved sets (the baseline's compressibility and friction came from these tests without the effect).")
        lines += ["", "| parameter | value | standard error |", "|---|---|---|"]
        for k, v in diag.winner_values.items():
            lines.append(f"| {k} | {v:.4g} | {diag.winner_std_error.get(k, float('nan')):.2g} |")
        # every damper parameter the winner changed: the discharge coefficient (rescaled), and the
        # quasi-static ones a carried candidate re-identified (baseline -> improved)
        changed = ["discharge_coefficient"] + [k for k in next(iter(diag.damper_sets.values()), {}) if k != "discharge_coefficient"
                                               and any(abs(diag.damper_sets[d][k] - diag.baseline_sets[d][k]) > 1e-9 * abs(diag.baseline_sets[d][k])
                                                       for d in diag.damper_sets)]
        lines += ["", "Improved damper parameters (" + ("discharge coefficient rescaled" if len(changed) == 1 else
                                                         "baseline -> improved; the discharge coefficient rescaled, the quasi-static "
                                                         "parameters re-identified") + " with the effect in the model):", "",
                  "| damper | " + " | ".join(changed) + " |", "|---|" + "---|" * len(changed)]
        for d, vals in diag.damper_sets.items():
            cells = [f"{vals['discharge_coefficient']:.4f}"] + [f"{diag.baseline_sets[d][k]:.4g} -> {vals[k]:.4g}" for k in changed[1:]]
            lines.append(f"| {d} | " + " | ".join(cells) + " |")
    return lines


def write_outputs(out: Path, diag, *, dataset, data_dir, effects, pset) -> list[Path]:
    """Write figures, diagnosis.toml, report.md, baseline_params.toml (and params.toml of the
    improved model when an effect was found) into ``out``; returns the paths."""
    import tomli_w

    out = Path(out)
    if diag.parameter_set is None:  # a Diagnosis made by the loop itself: attach what the files need
        diag = dataclasses.replace(diag, dataset=dataset, effects=list(effects), parameter_set=pset)
    save_parameter_set(diag.baseline, out / "baseline_params.toml")
    written = [out / "baseline_params.toml"]
    if diag.finding != "none" or diag.discovered:
        save_parameter_set(diag.model, out / "params.toml")  # what lsdjax.simulate --config params.toml simulates
        written.append(out / "params.toml")
    figs = [L.mismatch_map_figure(diag.located_before, out / "mismatch_map.png")]
    if diag.residuals_discovered:
        u = diag.unexplained
        shown = dataclasses.replace(diag, residuals_after=diag.residuals_discovered, finding=f"the term at {u.place}")
        figs.append(overlay_figure(shown, out / "overlays_beyond.png"))
    if diag.residuals_after:
        figs.append(L.spectra_figure(diag.residuals_before, diag.residuals_after, out / "residual_spectra.png",
                                     labels=("paper's model", f"with {diag.finding}")))
    figs.append(overlay_figure(diag, out / "overlays.png"))
    doc = toml_document(diag, data_dir, effects)
    _atomic_write(out / "diagnosis.toml", tomli_w.dumps(doc))
    n = diag.n_residuals
    lines = [f"# Diagnosis of {data_dir}", "",
             f"lsdjax.diagnose {__version__}; {len(effects)} candidate effects tested{_extensions(effects)}; {n} residual samples "
             f"(3-DOF model of every leg and drop against stroke, main force, aux force and body acceleration, "
             "each normalised by its noise rms estimated from the recording).", ""]
    if getattr(dataset, "synthetic", False):
        lines += ["**The dataset is SYNTHETIC** (its manifest says so).", ""]
    lines += finding_lines(diag)
    if diag.unexplained is not None:
        lines += ["", "## Beyond the catalogue", ""] + beyond_lines(diag)
    lines += ["", "## Where the paper's model misses (located)", ""] + [f"* {s}" for s in diag.located_before.findings]
    lines += ["", "![mismatch map](mismatch_map.png)", "", "## Candidate ranking", "",
              "chi2 per sample overall and per channel (stroke, main force, aux force, acceleration: each over its own samples).", "",
              "| candidate | k | chi2/N | stroke | main | aux | accel | delta chi2 | delta BIC | held-out gain | significant | status |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in diag.ranking:
        hg = ", ".join(f"{k} {100 * g:.1f} %" for k, g in s.heldout_gain.items() if np.isfinite(g)) or "-"
        status = "failed" if s.failed else ("converged" if s.converged else "iteration limit")
        if not s.failed and s.delta_chi2 > 5.0:
            status += ", above the baseline (not converged to its neutral limit)"
        if s.negligible:
            status += ", at a physically negligible size"
        if s.spoils:
            status += ", makes " + " and ".join(CH_LABEL.get(ch, ch) for ch in s.spoils) + " worse"
        per = " | ".join(f"{s.chi2_channels[ch] / max(diag.n_channel.get(ch, 1), 1):.3f}" for ch in CH_LABEL)
        lines.append(f"| {s.label} | {s.k} | {s.chi2 / n:.4f} | {per} | {s.delta_chi2:.0f} | {s.delta_bic:.0f} | {hg} | "
                     f"{'yes' if s.significant else 'no'} | {status} |")
    if diag.combination:
        lines += ["", "Pairs with the best single effect (criterion against that effect alone):", "",
                  "| model | k | chi2/N | delta BIC |", "|---|---|---|---|"]
        for s in diag.combination:
            lines.append(f"| {s.label} | {s.k} | {s.chi2 / n:.4f} | {s.delta_bic:.0f} |")
    lines += ["", f"Significance: delta BIC below -{_threshold()} and a held-out gain above 1 % both ways.", "",
              "## Table 6 RRMS (legs averaged), before and after", ""] + _table6(diag.rrms_before, diag.rrms_after)
    if diag.located_after is not None:
        lines += ["", "## After modelling it", ""] + [f"* {s}" for s in diag.located_after.findings]
        lines += ["", "![residual spectra](residual_spectra.png)"]
    lines += ["", "## Transducer nuisances and noise (not physics)", ""] + nuisance_lines(diag)
    lines += ["", "![overlays](overlays.png)", "", "## Notes", ""] + [f"* {x}" for x in diag.notes]
    lines += ["", "## Timings", ""] + [f"* {k}: {v:.1f} s" for k, v in diag.timings.items()]
    _atomic_write(out / "report.md", "\n".join(lines) + "\n")
    return [out / "report.md", out / "diagnosis.toml", *written, *figs]


def beyond_lines(diag) -> list[str]:
    """The report's "Beyond the catalogue" section: the answer in words, every place's form with its criterion
    and held-out gains, and the Table 6 RRMS and overlays with a significant term."""
    u = diag.unexplained
    n = diag.n_residuals
    lines = [("**Missing physics beyond the catalogue**: " if u.significant else "**No significant missing physics beyond the "
              "catalogue.** Best place tried: ") + u.text + ".", ""]
    lines += ["Each place's form: the terms of its library (at most three, indistinguishable ones merged) with the lowest "
              "chi2 + k ln N, the physical parameters refitted with them; refitted through the full model where marked, "
              "else linearised at the best model.", "",
              "| place | form | delta chi2 | delta BIC | held-out gain | refitted | significant |", "|---|---|---|---|---|---|---|"]
    for f in u.places:
        form = (" + ".join(f"{c:.3g} {t}" for t, c in zip(f.terms, f.coefficients)) or "-").replace("|", "\\|")
        hg = ", ".join(f"{k} {100 * g:.1f} %" for k, g in f.heldout.items()) or "-"
        lines.append(f"| {f.place} | {form} | {f.delta_chi2:.0f} | {f.delta_bic:.0f} | {hg} | {'yes' if f.refined else 'no'} | "
                     f"{'yes' if f.significant else 'no'} |")
    lines += ["", f"Significance: delta BIC below -{_threshold()} and a held-out gain above {100 * BEYOND_MIN_GAIN:g} % both ways "
              f"(a catalogue effect's margin is 1 %; this one is calibrated on null campaigns) ({u.passes} forward passes through every drop; chi2/N {u.chi2_before / n:.4f} with the "
              "best model)."]
    if diag.rrms_discovered:
        lines += ["", "Table 6 RRMS with the term (legs averaged), before and after:", ""]
        lines += _table6(diag.rrms_before, diag.rrms_discovered)
        lines += ["", "![overlays with the term](overlays_beyond.png)"]
    return lines


def _threshold():
    return f"{BIC_THRESHOLD:g}"


def nuisance_lines(diag) -> list[str]:
    """The profiled offsets and gains of the final model (``*``: beyond three standard errors) and
    each channel's noise model, as report lines."""
    rows = diag.nuisances.get("model") or diag.nuisances.get("baseline") or []
    out = [f"Profiled with the physics: {diag.nuisance_model or 'nothing'} (measured = gain x model + offset + noise; "
           "conditional standard errors). They are the transducers' errors and never a finding."]
    gains = [r for r in rows if "gain" in r]
    offs = [r for r in rows if "offset" in r]
    if gains:
        out += ["", "| transducer | leg | gain | standard error |", "|---|---|---|---|"]
        for r in gains:
            mark = "*" if abs(r["gain"] - 1.0) > 3.0 * r["gain_se"] else ""
            out.append(f"| {r['channel']} | {r['leg']} | {mark}{r['gain']:.5f}{mark} | {r['gain_se']:.2g} |")
    if offs:
        out += ["", "| test | channel | leg | offset | standard error |", "|---|---|---|---|---|"]
        for r in offs:
            mark = "*" if abs(r["offset"]) > 3.0 * r["offset_se"] else ""
            out.append(f"| {r['test']} | {r['channel']} | {r['leg'] or 'body'} | {mark}{r['offset']:.4g}{mark} | {r['offset_se']:.2g} |")
    if diag.noise:
        out += ["", "Noise models (from each transducer's free fall; colour = total / unpredictable variance, 1 for white):", "",
                "| channel | source | samples | AR order | innovation rms | total rms | colour |", "|---|---|---|---|---|---|---|"]
        for k, v in diag.noise.items():
            out.append(f"| {k} | {v['source']} | {v['n_quiet']} | {v['order']} | {v['sigma']:.3g} | {v['total_rms']:.3g} | {v['colour']:.2f} |")
    return out
