"""Timing helpers shared by the benchmarks: medians and tail percentiles of repeated calls."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def time_calls(fn: Callable[[], object], n: int, warmup: int = 50) -> np.ndarray:
    """Per-call wall time in microseconds of ``n`` calls of ``fn`` (after ``warmup`` calls)."""
    for _ in range(warmup):
        fn()
    out = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn()
        out[i] = (clock() - t0) / 1e3
    return out


def summary_us(samples_us: np.ndarray) -> dict[str, float]:
    return {"median_us": float(np.median(samples_us)), "p99_us": float(np.percentile(samples_us, 99))}


def print_row(name: str, s: dict[str, float], extra: str = "") -> None:
    print(f"  {name:<52s} median {s['median_us']:9.1f} us   p99 {s['p99_us']:9.1f} us  {extra}")
