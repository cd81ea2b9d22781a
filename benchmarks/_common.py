"""Helpers shared by the benchmark scripts: where the real data is, and how figures are printed."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from pathlib import Path

REAL_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "vr_table_setting_thomas.csv"


def percentiles(samples_s: list[float]) -> tuple[float, float]:
    """p50 and p99 of a list of durations, in milliseconds."""
    ordered = sorted(samples_s)
    p99 = ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))]
    return statistics.median(ordered) * 1e3, p99 * 1e3


def time_calls(fn: Callable[[], object], n: int, warmup: int = 20) -> list[float]:
    """Durations of ``n`` calls of ``fn``, in seconds, after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(n):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


def report(name: str, samples_s: list[float]) -> None:
    """Print one line: name, p50 and p99 in ms, and the call count."""
    p50, p99 = percentiles(samples_s)
    print(f"{name:<52} p50 {p50:9.4f} ms   p99 {p99:9.4f} ms   ({len(samples_s)} calls)")
