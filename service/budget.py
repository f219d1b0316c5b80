"""A byte budget shared by concurrent builds, with a bounded queue of waiters.

Map builds take about ``MAP_BUILD_BYTES_PER_PIXEL`` bytes a pixel while they
run (the tables, the valid mask, the ``.npz`` body). :class:`ByteBudget` lets
builds run together while their estimates fit the budget; the others wait, at
most ``max_waiting`` of them and at most ``wait_seconds`` each, and the rest are
told to come back later (503 with ``Retry-After``) instead of growing the
process until the machine swaps.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

from service.errors import UnavailableError


class ByteBudget:
    def __init__(self, limit: int, max_waiting: int, wait_seconds: float) -> None:
        self.limit = limit
        self.max_waiting = max_waiting
        self.wait_seconds = wait_seconds
        self.used = 0
        self.waiting = 0
        self.peak = 0
        self._cond = threading.Condition()

    @contextmanager
    def reserve(self, nbytes: int, what: str) -> Iterator[None]:
        """Hold ``nbytes`` of the budget while the block runs.

        One reservation larger than the whole budget runs alone (the size limits
        bound it), never forever refused.

        Raises:
            UnavailableError: (503, ``Retry-After``) when the queue is full or the
                wait would pass ``wait_seconds``.
        """
        deadline = time.monotonic() + self.wait_seconds
        with self._cond:
            if not self._fits(nbytes):
                if self.waiting >= self.max_waiting:
                    raise self._busy(what, "the queue of waiting builds is full")
                self.waiting += 1
                try:
                    while not self._fits(nbytes):
                        left = deadline - time.monotonic()
                        if left <= 0:
                            raise self._busy(what, f"no room within {self.wait_seconds:g} s")
                        self._cond.wait(left)
                finally:
                    self.waiting -= 1
            self.used += nbytes
            self.peak = max(self.peak, self.used)
        try:
            yield
        finally:
            with self._cond:
                self.used -= nbytes
                self._cond.notify_all()

    def _fits(self, nbytes: int) -> bool:
        return self.used == 0 or self.used + nbytes <= self.limit

    def _busy(self, what: str, why: str) -> UnavailableError:
        retry = max(1, math.ceil(self.wait_seconds / 2))
        return UnavailableError(
            f"{what} must wait for memory ({why}; {self.used} of {self.limit} bytes of the "
            f"build budget in use); retry later",
            retry_after=retry,
        )
