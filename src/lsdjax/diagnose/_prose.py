"""The sentences and cross-channel patterns of a located mismatch (plain Python over the findings).

:func:`_channel_sentence` words one :class:`~._statistics.ChannelFinding` with its numbers;
:func:`_patterns` classifies the significant channels across families, tests, legs, landing
conditions and test kinds, and returns the pattern labels, sentences and the headline's clauses
that :func:`._locate.locate` assembles into its findings.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ._spectra import BAND_FACTOR
from ._statistics import _FAMILY_ORDER, ChannelFinding, StateStat


def _unit(name: str) -> tuple[str, float]:
    if name.endswith("_m_s2"):
        return "m/s^2", 1.0
    if name.endswith("_m_s"):
        return "m/s", 1.0
    if name.endswith("_N"):
        return "kN", 1e-3
    if name.endswith("_m"):
        return "mm", 1e3
    if name.endswith("_Pa"):
        return "MPa", 1e-6
    return "", 1.0


def _fmt_range(name: str, lo: float, hi: float) -> str:
    u, k = _unit(name)
    return f"{lo * k:.3g} to {hi * k:.3g}{(' ' + u) if u else ''}"


def _top_state(c: ChannelFinding) -> StateStat | None:
    return max(c.states, key=lambda s: s.top.rms) if c.states else None


def _corr_state(c: ChannelFinding) -> StateStat | None:
    return max(c.states, key=lambda s: abs(s.corr)) if c.states else None


def _x(v: float) -> str:
    return "inf" if math.isinf(v) else f"{v:.1f}"


def _channel_sentence(c: ChannelFinding) -> str:
    parts = [f"{c.label}: residual {_x(c.excess)}x the noise floor (rrms {100 * c.rrms:.1f}%, noise rms {c.noise_rms:.3g})"]
    if c.dominant_phase is not None:
        p = c.phase(c.dominant_phase)
        parts.append(
            f"{100 * p.excess_energy_fraction:.0f}% of it in the {p.name} phase "
            f"({p.t0_s:.3f}-{p.t1_s:.3f} s, {_x(p.excess)}x the noise floor there)"
        )
    sp = c.spectrum
    if sp.significant:
        parts.append(
            f"spectral peak at {sp.peak_hz:.1f} Hz (half-power width {sp.peak_width_hz:.1f} Hz, "
            f"{_x(sp.peak_ratio)}x the noise floor, "
            f"{sp.peak_vs_measured:.2g}x the measured signal there; above {BAND_FACTOR:.0f}x the noise floor "
            f"over {sp.band_lo_hz:.1f}-{sp.band_hi_hz:.1f} Hz)"
        )
    else:
        parts.append(f"no spectral peak above {BAND_FACTOR:.0f}x the noise floor (broadband)")
    top = _top_state(c)
    if top is not None:
        parts.append(
            f"largest where {top.name} is {_fmt_range(top.name, top.top.lo, top.top.hi)} "
            f"({_x(top.top.excess)}x the noise floor, mean {top.top.mean:+.3g})"
        )
        cs = _corr_state(c)
        parts.append(f"correlation with {cs.name} {cs.corr:+.2f}")
        for st in c.states:
            if st.compression_excess is not None and st.extension_excess is not None:
                parts.append(
                    f"{st.name}: {_x(st.compression_excess)}x the noise floor in compression "
                    f"(corr {st.compression_corr:+.2f}) vs {_x(st.extension_excess)}x in extension "
                    f"(corr {st.extension_corr:+.2f})"
                )
    return ", ".join(parts)


def _join(items: Sequence[str]) -> str:
    items = list(items)
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def _family_label(fams: Sequence[str], present: Sequence[str]) -> str:
    fs = set(fams)
    if not fs:
        return "none"
    if len(fs) == len(set(present)) and len(fs) > 1:
        return "all drop channels"
    if fs == {"stroke", "main force"}:
        return "stroke and force together"
    if fs == {"main force", "aux force"}:
        return "main and aux force together"
    if len(fs) == 1:
        return f"{fams[0]} only"
    return _join([f for f in _FAMILY_ORDER if f in fs] + sorted(fs - set(_FAMILY_ORDER))) + " together"


def _fam_sorted(fams: set[str]) -> list[str]:
    return [f for f in _FAMILY_ORDER if f in fams] + sorted(fams - set(_FAMILY_ORDER))


def _patterns(chs: Sequence[ChannelFinding]) -> tuple[dict[str, str], list[str], dict[str, str]]:
    """Pattern labels, pattern sentences and clause pieces for the headline."""
    pat: dict[str, str] = {}
    sentences: list[str] = []
    drops = [c for c in chs if c.kind == "drop"]
    qs = [c for c in chs if c.kind == "quasi_static"]
    sig_d = [c for c in drops if c.significant]
    sig_q = [c for c in qs if c.significant]
    sig = [c for c in chs if c.significant]
    if not sig:
        return pat, sentences, {}
    lead = max(sig, key=lambda c: c.excess)
    pat["leading"] = lead.family

    if drops:
        present = _fam_sorted({c.family for c in drops})
        fams = _fam_sorted({c.family for c in sig_d})
        pat["drop_channels"] = _family_label(fams, present)
        tests = sorted({c.test for c in drops})
        stests = sorted({c.test for c in sig_d})
        if not stests:
            pat["drop_tests"] = "none"
        elif stests == tests:
            pat["drop_tests"] = f"all drops ({', '.join(tests)})" if len(tests) > 1 else f"the drop ({tests[0]})"
        else:
            pat["drop_tests"] = f"{', '.join(stests)} only (of {len(tests)} drops)"
        # per-leg consistency, over leg channels of the drops
        legs_all = sorted({c.damper for c in drops if c.damper is not None})
        legs_sig = sorted({c.damper for c in sig_d if c.damper is not None})
        if legs_all and len(legs_all) > 1:
            if not legs_sig:
                pat["legs"] = "none (no leg channel significant)"
            elif legs_sig == legs_all:
                # all legs; also say whether the legs agree in size
                per_leg = {}
                for d in legs_all:
                    xs = [c.excess for c in sig_d if c.damper == d]
                    per_leg[d] = max(xs)
                lo, hi = min(per_leg.values()), max(per_leg.values())
                pat["legs"] = "all legs"
                pat["legs_spread"] = f"largest leg excess {lo:.1f}x to {hi:.1f}x"
            elif len(legs_sig) == 1:
                pat["legs"] = f"one leg only (damper {legs_sig[0]})"
            else:
                pat["legs"] = f"legs {', '.join(map(str, legs_sig))} of {len(legs_all)}"
        # amplitude dependence: mismatch rms per condition on matched channels
        conds = sorted({c.condition for c in drops if c.condition is not None})
        if len(conds) >= 2:
            keys = {(c.channel, c.damper) for c in sig_d}
            by = {(c.condition, c.channel, c.damper): c for c in drops}
            lo_c = conds[0]
            texts, worse = [], []
            for hc in conds[1:]:
                ratios, rr_lo, rr_hi = [], [], []
                for ch, dm in keys:
                    a, b = by.get((lo_c, ch, dm)), by.get((hc, ch, dm))
                    if a is None or b is None:
                        continue
                    if a.mismatch_rms > 0:
                        ratios.append(b.mismatch_rms / a.mismatch_rms)
                    elif b.mismatch_rms > 0:
                        ratios.append(math.inf)
                    rr_lo.append(a.rrms)
                    rr_hi.append(b.rrms)
                if not ratios:
                    continue
                q = float(np.median(ratios))
                txt = (
                    f"mismatch rms in condition {hc} {_x(q)}x that of condition {lo_c} "
                    f"(median over {len(ratios)} channels; rrms {100 * np.median(rr_hi):.1f}% vs "
                    f"{100 * np.median(rr_lo):.1f}%)"
                )
                texts.append(txt)
                if q > 1.25:
                    worse.append(f"condition {hc} worse than condition {lo_c}")
                elif q < 0.8:
                    worse.append(f"condition {lo_c} worse than condition {hc}")
                else:
                    worse.append(f"similar in conditions {lo_c} and {hc}")
            if worse:
                pat["conditions"] = "; ".join(worse)
                pat["conditions_detail"] = "; ".join(texts)
    if qs:
        if sig_q:
            d_all = sorted({c.damper for c in qs if c.damper is not None})
            d_sig = sorted({c.damper for c in sig_q if c.damper is not None})
            pat["quasi_static"] = (
                f"dampers {', '.join(map(str, d_sig))} of {len(d_all)}" if d_sig != d_all else "all dampers"
            )
        else:
            pat["quasi_static"] = "none"
    if drops and qs:
        if sig_d and sig_q:
            pat["scope"] = "quasi-static too"
        elif sig_d:
            pat["scope"] = "drops only"
        else:
            pat["scope"] = "quasi-static only"
    elif drops:
        pat["scope"] = "drops (no quasi-static residuals given)"
    else:
        pat["scope"] = "quasi-static (no drop residuals given)"

    # sentences
    if drops and sig_d:
        s = f"Pattern in the drops: significant excess in {pat['drop_channels']}, in {pat['drop_tests']}"
        if "legs" in pat:
            s += f"; legs: {pat['legs']}"
            if "legs_spread" in pat:
                s += f" ({pat['legs_spread']})"
        if "conditions" in pat:
            s += f"; {pat['conditions']}: {pat['conditions_detail']}"
        s += "."
        sentences.append(s)
    if qs:
        if sig_q:
            top_q = max(sig_q, key=lambda c: c.excess)
            sentences.append(
                f"Quasi-static tests: significant excess in {pat['quasi_static']} "
                f"(largest {top_q.test}, {_x(top_q.excess)}x the noise floor); scope: {pat['scope']}."
            )
        else:
            mx = max(c.excess for c in qs)
            sentences.append(
                f"Quasi-static tests: all within {mx:.1f}x the noise floor; scope: {pat['scope']}."
            )
    # headline clause
    clause: dict[str, str] = {}
    same = [c for c in chs if c.channel == lead.channel and c.damper == lead.damper and c.kind == lead.kind]
    same_sig = sorted({c.test for c in same if c.significant})
    all_tests = sorted({c.test for c in same})
    kind_word = "drops" if lead.kind == "drop" else "quasi-static tests"
    if len(all_tests) > 1:
        clause["where"] = (
            f"found in all {kind_word}" if same_sig == all_tests else f"found in {', '.join(same_sig)} only"
        )
    if lead.kind == "drop" and qs:
        clause["other"] = "also in the quasi-static tests" if sig_q else "not in the quasi-static tests"
    if lead.kind == "quasi_static" and drops:
        clause["other"] = "also in the drops" if sig_d else "not in the drops"
    scope = {"drops only": "drops-only", "quasi-static only": "quasi-static-only"}.get(pat["scope"], pat["scope"])
    if pat["scope"].startswith("drops ("):
        scope = "drop"
    elif pat["scope"].startswith("quasi-static ("):
        scope = "quasi-static"
    what = f"a {scope}, {lead.family}-led mismatch"
    extra = []
    if lead.kind == "drop" and "drop_channels" in pat:
        extra.append(pat["drop_channels"])
    if lead.kind == "drop" and pat.get("legs", "").startswith("one leg"):
        extra.append(pat["legs"])
    if extra:
        what += f" ({'; '.join(extra)})"
    clause["what"] = what
    return pat, sentences, clause
