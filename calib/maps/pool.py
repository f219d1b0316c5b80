"""Reuse of the memory of dropped remap tables, so new tables do not pay for fresh pages.

Writing tables into new memory costs more than computing them: every 4 KB
page is faulted in and zeroed by the kernel on first touch (docs/benchmarks.md,
"What the kernels' profile found"), and whether ``malloc`` hands back memory
already touched depends on the heap's history, from one call to the next of one
and the same loop. :data:`TABLE_POOL` keeps the buffers of the
most recent tables and hands one out again, as an array of the wanted shape
and dtype, once nothing refers to it any more.

"Nothing refers to it" is CPython's reference count of the pool's buffer: the
arrays handed out and every view of them (numpy views keep their base alive)
hold references, so a buffer is reused only when the pool's own reference is
the last one. The pool holds at most :attr:`BufferPool.limit` bytes of buffers
in all (in use or not); to make room it forgets its oldest buffers (one still
in use is then an ordinary array, freed when its user drops it), so at most
``limit`` bytes stay allocated when every table has been dropped. Buffers
under :attr:`BufferPool.min_bytes` are not pooled (``malloc`` reuses small
blocks well). ``limit = 0`` turns the pool off.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import DTypeLike, NDArray

#: Default limit: a few 1080p table sets (a float32 set is 1920 x 1080 x 8 bytes).
DEFAULT_LIMIT = 64 << 20
#: Smaller buffers are left to malloc.
DEFAULT_MIN_BYTES = 1 << 20
# A buffer's reference count when the pool's list holds the only reference
# (the list's, and getrefcount's own argument).
_UNUSED_REFCOUNT = 2


class BufferPool:
    """Buffers of equal size handed out again once their arrays are gone (thread-safe)."""

    def __init__(self, limit: int = DEFAULT_LIMIT, min_bytes: int = DEFAULT_MIN_BYTES) -> None:
        self._lock = threading.Lock()
        self._buffers: list[NDArray[np.uint8]] = []  # oldest first
        self.min_bytes = min_bytes
        self._limit = 0
        self.limit = limit
        self.reused = 0
        self.allocated = 0

    @property
    def limit(self) -> int:
        """Most bytes of buffers held (0: no pooling)."""
        return self._limit

    @limit.setter
    def limit(self, value: int) -> None:
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"pool limit must be an integer >= 0 bytes, got {value!r}")
        with self._lock:
            self._limit = value
            self._make_room(0)

    def empty(self, shape: Sequence[int], dtype: DTypeLike) -> NDArray[Any]:
        """``np.empty(shape, dtype)``, in the memory of a dropped buffer of this size if one is free."""
        dt = np.dtype(dtype)
        nbytes = int(np.prod(shape, dtype=np.int64)) * dt.itemsize
        if nbytes < self.min_bytes or nbytes > self._limit:
            return np.empty(shape, dt)
        with self._lock:
            buffer = self._take(nbytes)
            if buffer is None:
                self._make_room(nbytes)
                if self.held_bytes + nbytes > self._limit:
                    return np.empty(shape, dt)
                buffer = np.empty(nbytes, np.uint8)
                self.allocated += 1
            else:
                self.reused += 1
            self._buffers.append(buffer)  # the most recently used last
            return buffer.view(dt).reshape(shape)

    def _take(self, nbytes: int) -> NDArray[np.uint8] | None:
        for i in range(len(self._buffers)):
            if self._buffers[i].nbytes == nbytes and self._unused(i):
                return self._buffers.pop(i)
        return None

    def _unused(self, i: int) -> bool:
        return sys.getrefcount(self._buffers[i]) == _UNUSED_REFCOUNT

    def _make_room(self, nbytes: int) -> None:
        """Forget the oldest buffers until ``nbytes`` more fit within the limit."""
        while self._buffers and self.held_bytes + nbytes > self._limit:
            self._buffers.pop(0)

    @property
    def held_bytes(self) -> int:
        """Bytes of the buffers the pool holds, in use or not."""
        return sum(b.nbytes for b in self._buffers)

    def idle_bytes(self) -> int:
        """Bytes held that no array uses: what the pool keeps allocated beyond the tables in use."""
        with self._lock:
            # By index: a loop variable would hold a reference of its own.
            return sum(
                self._buffers[i].nbytes for i in range(len(self._buffers)) if self._unused(i)
            )

    def clear(self) -> None:
        """Forget every buffer (those in use stay valid, as ordinary arrays)."""
        with self._lock:
            self._buffers.clear()


#: The pool the table builders allocate from (calib.maps).
TABLE_POOL = BufferPool()
