"""Interleaved timing: methods compared in one run take turns, so load on a
shared machine hits them alike and their ratio is meaningful.

Each round calls every method once, in an order rotated from round to round
(so no method always runs right after the same neighbour); the median and the
best round of each are reported, in wall time and in CPU time of the whole
process (every thread). :func:`contention` keeps a second CPU-bound process
busy beside the measurements, as on a shared CI machine.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

#: The two conditions every comparison of bench_maps / bench_points runs in.
MODES = ("alone", "beside a CPU-bound process")


@dataclass
class Timing:
    """Wall and CPU seconds of one method, one entry per round."""

    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)

    @property
    def median(self) -> float:
        return statistics.median(self.wall)

    @property
    def best(self) -> float:
        return min(self.wall)

    @property
    def cpu_median(self) -> float:
        return statistics.median(self.cpu)


def interleaved(
    methods: dict[str, Callable[[], object]], rounds: int = 15, warmup: int = 2
) -> dict[str, Timing]:
    """Time each method once per round, in rotating order, after ``warmup`` untimed calls."""
    for fn in methods.values():
        for _ in range(warmup):
            fn()
    names = list(methods)
    out = {name: Timing() for name in names}
    for k in range(rounds):
        for name in names[k % len(names) :] + names[: k % len(names)]:
            c0, t0 = time.process_time(), time.perf_counter()
            methods[name]()
            t1, c1 = time.perf_counter(), time.process_time()
            out[name].wall.append(t1 - t0)
            out[name].cpu.append(c1 - c0)
    return out


def interleaved_medians(
    methods: dict[str, Callable[[], object]], repeat: int = 9, warmup: int = 1
) -> dict[str, float]:
    """Median wall time (s) of each method over ``repeat`` rounds, one call each per round."""
    return {k: t.median for k, t in interleaved(methods, repeat, warmup).items()}


@contextmanager
def contention(active: bool = True) -> Iterator[None]:
    """A second process spinning on one CPU for the duration (nothing when not ``active``)."""
    if not active:
        yield
        return
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.2)  # let it reach the run queue
        yield
    finally:
        spinner.terminate()
        spinner.wait(timeout=10)


def load_average() -> str:
    one, five, fifteen = os.getloadavg()
    return f"{one:.1f} / {five:.1f} / {fifteen:.1f}"


def ms(seconds: float) -> str:
    return f"{1e3 * seconds:.1f} ms"
