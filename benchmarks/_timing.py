"""Timing helper the benchmark scripts share (private: not a benchmark of its own)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_us_per_call(fn: Callable[[int], None], n: int, runs: int) -> float:
    """Median over ``runs`` of the wall time per call [us] of ``fn(n)``, which makes ``n``
    calls, after a warm-up of ``n // 10``."""
    fn(max(1, n // 10))
    samples = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn(n)
        samples.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(samples)
