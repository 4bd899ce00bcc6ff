"""Shared timing for the benchmarks: wall time of the best of ``repeat`` calls."""

from __future__ import annotations

import time


def best_of(fn, repeat: int = 3) -> float:
    """Smallest wall time (s) of ``repeat`` calls of ``fn()``: the least noisy estimate on a shared machine."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)
