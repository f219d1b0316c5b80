"""The service's one bounded cache: a thread-safe LRU, bounded in bytes or in entries."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

V = TypeVar("V")


class ByteLRU(Generic[V]):
    """Keep the most recently used values while their total size is <= ``limit`` bytes.

    A value larger than the limit is built and returned but not kept. Two
    threads asking for the same missing key build it once: the second waits
    for the first.
    """

    def __init__(self, limit: int, size_of: Callable[[V], int]) -> None:
        """``limit`` is the most bytes kept, ``size_of`` a value's size in bytes (or both
        in entries: :meth:`counted`)."""
        self.limit = limit
        self._size_of = size_of
        self._items: OrderedDict[Hashable, tuple[V, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self._building: dict[Hashable, threading.Lock] = {}
        self.hits = 0
        self.misses = 0

    @classmethod
    def counted(cls, entries: int) -> ByteLRU[V]:
        """A cache that keeps at most ``entries`` values, whatever their size."""
        return cls(entries, lambda _: 1)

    @property
    def bytes(self) -> int:
        return self._bytes

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key: Hashable) -> V | None:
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
                self._put(key, value)
            finally:
                with self._lock:
                    self._building.pop(key, None)
            with self._lock:
                self.misses += 1
            return value, False

    def _put(self, key: Hashable, value: V) -> None:
        size = self._size_of(value)
        with self._lock:
            if size > self.limit:
                return
            old = self._items.pop(key, None)
            if old is not None:
                self._bytes -= old[1]
            self._items[key] = (value, size)
            self._bytes += size
            while self._bytes > self.limit and self._items:
                _, (_, evicted) = self._items.popitem(last=False)
                self._bytes -= evicted

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._bytes = 0
