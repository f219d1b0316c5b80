"""A thread-safe LRU cache bounded in size: the one bounded cache of the library and the service.

Sizes are whatever ``size_of`` says (bytes for serialised maps, 1 per item by
default, so ``limit`` is then a count). A value larger than the limit is built and
returned but not kept. Two threads asking for the same missing key build it once:
the second waits for the first.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

V = TypeVar("V")


def _one(_: object) -> int:
    return 1


class BoundedLRU(Generic[V]):
    """Keep the most recently used values while their total size is at most ``limit``.

    Args:
        limit: the largest total size kept (0 keeps nothing).
        size_of: a value's size (default 1 per item: ``limit`` counts items).
    """

    def __init__(self, limit: int, size_of: Callable[[V], int] = _one) -> None:
        self.limit = limit
        self._size_of = size_of
        self._items: OrderedDict[Hashable, tuple[V, int]] = OrderedDict()
        self._size = 0
        self._lock = threading.Lock()
        self._building: dict[Hashable, threading.Lock] = {}
        self.hits = 0
        self.misses = 0

    @property
    def size(self) -> int:
        """The total size of the values kept."""
        return self._size

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key: Hashable) -> V | None:
        """The value kept under ``key`` (now the most recent), or None."""
        with self._lock:
            item = self._items.get(key)
            if item is None:
                return None
            self._items.move_to_end(key)
            return item[0]

    def get_or_build(self, key: Hashable, build: Callable[[], V]) -> tuple[V, bool]:
        """The cached value and True, or a freshly built (and cached) one and False."""
        with self._lock:
            item = self._items.get(key)
            if item is not None:
                self._items.move_to_end(key)
                self.hits += 1
                return item[0], True
            gate = self._building.setdefault(key, threading.Lock())
        with gate:
            cached = self.get(key)
            if cached is not None:
                with self._lock:
                    self.hits += 1
                return cached, True
            try:
                value = build()
                self.put(key, value)
            finally:
                with self._lock:
                    self._building.pop(key, None)
            with self._lock:
                self.misses += 1
            return value, False

    def put(self, key: Hashable, value: V) -> None:
        """Keep ``value`` under ``key``, dropping the least recently used beyond the limit."""
        size = self._size_of(value)
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self._size -= old[1]
            if size > self.limit:
                return
            self._items[key] = (value, size)
            self._size += size
            while self._size > self.limit and self._items:
                _, (_, evicted) = self._items.popitem(last=False)
                self._size -= evicted

    def clear(self) -> None:
        """Drop every value."""
        with self._lock:
            self._items.clear()
            self._size = 0
