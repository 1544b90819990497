"""A one-screen text summary of a dataset (used by ``python -m lsdjax.data check``)."""

from __future__ import annotations

from collections.abc import Iterable

from ._records import Dataset, DropTest, QuasiStaticTest

__all__ = ["summarize_dataset"]


def _ranges(nums: Iterable[int]) -> str:
    """``[1, 2, 3, 5]`` -> ``"1-3,5"``."""
    nums = sorted(nums)
    parts: list[str] = []
    i = 0
    while i < len(nums):
        j = i
        while j + 1 < len(nums) and nums[j + 1] == nums[j] + 1:
            j += 1
        parts.append(str(nums[i]) if i == j else f"{nums[i]}-{nums[j]}")
        i = j + 1
    return ",".join(parts)


def _channels(test: QuasiStaticTest | DropTest) -> str:
    if isinstance(test, QuasiStaticTest):
        out = ["stroke", "force"]
    else:
        out = []
        for label, chan in (("stroke", test.stroke_m), ("main", test.main_force_N), ("aux", test.aux_force_N)):
            if chan:
                out.append(f"{label} {_ranges(chan)}")
        if test.accel_m_s2 is not None:
            out.append("accel")
    if test.extra_columns:
        out.append(f"+{len(test.extra_columns)} extra")
    return ", ".join(out)


def summarize_dataset(ds: Dataset) -> str:
    """Dataset name, synthetic or not, and per test: id, kind, damper(s) or
    condition, channels, duration, sample rate, rows; then what is missing."""
    kind = "SYNTHETIC (made by a simulator)" if ds.synthetic else "measured (not marked synthetic)"
    lines = [
        f"dataset  {ds.name}   [{ds.format}]",
        f"data     {kind}",
    ]
    if ds.path is not None:
        lines.append(f"folder   {ds.path}")
    if ds.description:
        desc = " ".join(ds.description.split())
        lines.append(f"about    {desc[:100] + ('...' if len(desc) > 100 else '')}")
    nq, nd = len(ds.quasi_static()), len(ds.drops())
    lines.append(f"tests    {len(ds)} ({nq} quasi-static, {nd} drop); dampers {_ranges(ds.dampers())}")
    lines.append("")
    rows = [("id", "kind", "damper/cond", "rows", "rate Hz", "duration s", "channels")]
    for t in ds:
        who = f"damper {t.damper}" if isinstance(t, QuasiStaticTest) else f"cond {t.condition}, d {_ranges(t.dampers)}"
        rows.append(
            (t.id, t.kind, who, str(t.n_samples), f"{t.sample_rate_hz:g}", f"{t.duration_s:.4g}", _channels(t))
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    for r in rows:
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[-1])
    missing = [(t.id, t.missing_channels()) for t in ds.drops() if t.missing_channels()]
    if missing:
        lines.append("")
        for tid, names in missing:
            lines.append(f"missing  {tid}: {', '.join(names)}")
    return "\n".join(lines)
