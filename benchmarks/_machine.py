"""The machine line of a benchmark's report (imported by the benchmark scripts beside it)."""

import os
import platform


def describe() -> str:
    """Architecture, the processor's model name (Linux) and the CPU count."""
    try:
        cpu = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
    except (OSError, StopIteration):
        cpu = platform.processor() or "?"
    return f"{platform.machine()} {cpu}, {os.cpu_count()} CPUs"


def stamp() -> str:
    """``- machine: ...; YYYY-MM-DD HH:MM UTC``: the first line of a benchmark's report."""
    import datetime

    return f"- machine: {describe()}; {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC"
