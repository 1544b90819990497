"""Transducer zero offsets of drop records, from their free fall, and gain corrections (numpy only).

During a drop's free fall (release to just before touchdown) every true drop signal is known:
the damper hangs at full extension (stroke 0, main and auxiliary strut forces 0) and the body
accelerates at ``-g`` (kinematic acceleration, upward positive; ``shared/DATA_FORMAT.md``).  A
recorded channel's mean there, less that value, is its zero offset; its standard error is the
long-run one of the channel's noise model (:class:`lsdjax.data.ChannelNoise`: coloured noise
averages down more slowly than white).  Addition (the paper's recordings are taken as zeroed).

A force transducer's gain error is not visible in the free fall (the true force is zero there); it
is estimated against a model (:class:`Gain`, from :func:`lsdjax.identify`'s drop stage) and divided
out of the records by :func:`remove_gains`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._noise import estimate_noise, free_fall_mask
from ._records import Dataset, DropTest

__all__ = ["Offset", "Gain", "free_fall_offsets", "remove_offsets", "remove_gains"]

MIN_FREE_FALL_SAMPLES = 50  # fewer than this before touchdown: no offset is estimated


@dataclasses.dataclass(frozen=True)
class Offset:
    """One recorded series' zero offset (channel units) with its standard error and the number of
    free-fall samples it rests on.  ``leg`` is None for the body acceleration."""

    test: str
    channel: str
    leg: object
    value: float
    std_error: float
    n_samples: int

    @property
    def significant(self) -> bool:
        """Larger than three standard errors."""
        return abs(self.value) > 3.0 * self.std_error


def _long_run_se(segment: np.ndarray) -> float:
    """Standard error of a segment's mean under its AR noise model: ``sigma / |A(1)| / sqrt(n)``."""
    nm = estimate_noise([segment], fallback=segment)
    a1 = abs(float(np.sum(nm.ar)))
    return nm.sigma / max(a1, 1e-3) / math.sqrt(segment.size)


@dataclasses.dataclass(frozen=True)
class Gain:
    """One force transducer's gain factor (``measured = value * true``), shared by every drop it
    recorded, with its standard error.  ``tests`` names the drops it rests on."""

    channel: str
    leg: int
    value: float
    std_error: float
    tests: tuple

    @property
    def significant(self) -> bool:
        """Further from 1 than three standard errors."""
        return abs(self.value - 1.0) > 3.0 * self.std_error


def free_fall_offsets(dataset: Dataset, gravity_m_s2: float) -> list[Offset]:
    """The zero offset of every drop channel (stroke, main and aux force per leg, body acceleration),
    each from its own drop's free fall; none for a drop whose free fall is shorter than
    :data:`MIN_FREE_FALL_SAMPLES` samples."""
    out = []
    for t in sorted(dataset.drops(), key=lambda x: x.condition):
        quiet = free_fall_mask(t.time_s, t.stroke_m.values())
        n = int(np.count_nonzero(quiet))
        if n < MIN_FREE_FALL_SAMPLES:
            continue
        for ch in ("stroke_m", "main_force_N", "aux_force_N"):
            for leg, x in sorted(getattr(t, ch).items()):
                seg = np.asarray(x)[quiet]
                out.append(Offset(t.id, ch, leg, float(np.mean(seg)), _long_run_se(seg), n))
        if t.accel_m_s2 is not None:
            seg = np.asarray(t.accel_m_s2)[quiet]
            out.append(Offset(t.id, "accel_m_s2", None, float(np.mean(seg)) + float(gravity_m_s2), _long_run_se(seg), n))
    return out


def remove_offsets(dataset: Dataset, offsets: list[Offset]) -> Dataset:
    """A copy of ``dataset`` with each offset subtracted from its series (quasi-static tests untouched)."""
    by_test: dict = {}
    for o in offsets:
        by_test.setdefault(o.test, []).append(o)
    tests = []
    for t in dataset.tests:
        if not isinstance(t, DropTest) or t.id not in by_test:
            tests.append(t)
            continue
        chans = {ch: dict(getattr(t, ch)) for ch in ("stroke_m", "main_force_N", "aux_force_N")}
        acc = t.accel_m_s2
        for o in by_test[t.id]:
            if o.channel == "accel_m_s2":
                acc = np.asarray(acc) - o.value
            else:
                chans[o.channel][o.leg] = np.asarray(chans[o.channel][o.leg]) - o.value
        tests.append(dataclasses.replace(t, accel_m_s2=acc, **chans))
    return dataclasses.replace(dataset, tests=tuple(tests))


def remove_gains(dataset: Dataset, gains: list[Gain]) -> Dataset:
    """A copy of ``dataset`` with each drop series of a gain's channel and leg divided by the gain
    (quasi-static tests untouched: the test machine has its own load cell)."""
    factor = {(g.channel, int(g.leg)): float(g.value) for g in gains}
    tests = []
    for t in dataset.tests:
        if not isinstance(t, DropTest):
            tests.append(t)
            continue
        chans = {ch: {leg: (np.asarray(x) / factor[(ch, int(leg))] if (ch, int(leg)) in factor else x)
                      for leg, x in getattr(t, ch).items()} for ch in ("main_force_N", "aux_force_N")}
        tests.append(dataclasses.replace(t, **chans))
    return dataclasses.replace(dataset, tests=tuple(tests))
