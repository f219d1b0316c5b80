"""Interleaved timing: methods compared in one run take turns, so load on a
shared machine hits them alike and their ratio is meaningful."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def interleaved_medians(
    methods: dict[str, Callable[[], object]], repeat: int = 9, warmup: int = 1
) -> dict[str, float]:
    """Median wall time (s) of each method over ``repeat`` rounds, one call each per round."""
    for fn in methods.values():
        for _ in range(warmup):
            fn()
    times: dict[str, list[float]] = {name: [] for name in methods}
    for _ in range(repeat):
        for name, fn in methods.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(ts) for name, ts in times.items()}
