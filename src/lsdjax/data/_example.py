"""Small valid example records (for tests, benchmarks and documentation).

The signals are simple analytic shapes plus seeded noise, within every limit
of the format; they are *not* physics and carry no meaning beyond "valid".
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._records import DropTest, QuasiStaticTest

__all__ = ["example_quasi_static", "example_drop", "example_tests"]


def example_quasi_static(
    damper: int = 1, rows: int = 50, *, sample_rate_hz: float = 30.0, seed: int = 0, **optional
) -> QuasiStaticTest:
    """A compression/extension cycle of ``rows`` samples at ``sample_rate_hz``."""
    rng = np.random.default_rng(seed + 1000 * damper)
    t = np.arange(rows) / sample_rate_hz
    period = t[-1] if rows > 1 else 1.0
    phase = t / period
    stroke = 0.1 * (1.0 - np.abs(2.0 * phase - 1.0)) + 1e-5 * rng.standard_normal(rows)
    stroke = np.maximum(stroke, 0.0)
    force = -2.0e4 * (0.2 + stroke / 0.1) * np.where(phase < 0.5, 1.0, 0.6) + 5.0 * rng.standard_normal(rows)
    fields = dict(id=f"qs-d{damper}", file=f"qs_d{damper}.csv", speed_m_s=2.0e-4)
    fields.update(optional)
    return QuasiStaticTest(
        damper=damper, sample_rate_hz=sample_rate_hz, time_s=t, stroke_m=stroke, force_N=force, **fields
    )


def example_drop(
    condition: int = 1,
    rows: int = 50,
    dampers: Sequence[int] = (1, 2, 3, 4),
    *,
    sample_rate_hz: float = 5000.0,
    aux: bool = True,
    main: bool = True,
    accel: bool = True,
    seed: int = 0,
    **optional,
) -> DropTest:
    """A drop of ``rows`` samples at ``sample_rate_hz`` with every channel of
    every damper (unless ``aux``/``main``/``accel`` are false)."""
    rng = np.random.default_rng(seed + 7 * condition)
    t = np.arange(rows) / sample_rate_hz
    stroke, mainf, auxf = {}, {}, {}
    for k in dampers:
        x = 0.05 * np.sin(np.pi * t / max(t[-1], 1e-9)) ** 2 * (1 + 0.05 * k)
        stroke[k] = x + 1e-6 * rng.standard_normal(rows)
        mainf[k] = -3.0e4 * x / 0.05 + 10.0 * rng.standard_normal(rows)
        auxf[k] = 1.0e3 * np.cos(2 * np.pi * 20 * t) + rng.standard_normal(rows)
    fields = dict(id=f"drop-c{condition}", file=f"drop_c{condition}.csv", drop_height_m=0.04)
    fields.update(optional)
    return DropTest(
        condition=condition,
        sample_rate_hz=sample_rate_hz,
        dampers=tuple(dampers),
        time_s=t,
        stroke_m=stroke,
        main_force_N=mainf if main else {},
        aux_force_N=auxf if aux else {},
        accel_m_s2=(-9.81 + 30.0 * np.sin(2 * np.pi * 8 * t) + 0.1 * rng.standard_normal(rows)) if accel else None,
        **fields,
    )


def example_tests(
    qs_rows: int = 50, drop_rows: int = 50, n_dampers: int = 4, n_drops: int = 2, seed: int = 0
) -> list[QuasiStaticTest | DropTest]:
    """One quasi-static test per damper and ``n_drops`` drops of all dampers."""
    dampers = tuple(range(1, n_dampers + 1))
    tests: list[QuasiStaticTest | DropTest] = [example_quasi_static(k, qs_rows, seed=seed) for k in dampers]
    tests += [example_drop(c, drop_rows, dampers, seed=seed) for c in range(1, n_drops + 1)]
    return tests
