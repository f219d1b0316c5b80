"""calib.cache.BoundedLRU: eviction order, size bounds, and one build per missing key."""

from __future__ import annotations

import threading

from calib.cache import BoundedLRU


def test_counts_items_by_default_and_drops_the_least_recently_used() -> None:
    cache: BoundedLRU[str] = BoundedLRU(2)
    cache.put("a", "A")
    cache.put("b", "B")
    assert cache.get("a") == "A"  # now "b" is the least recently used
    cache.put("c", "C")
    assert cache.get("b") is None
    assert (cache.get("a"), cache.get("c"), len(cache), cache.size) == ("A", "C", 2, 2)


def test_sizes_bound_the_total_and_an_oversized_value_is_not_kept() -> None:
    cache: BoundedLRU[bytes] = BoundedLRU(10, size_of=len)
    cache.put("a", b"x" * 6)
    cache.put("b", b"x" * 4)
    assert cache.size == 10
    cache.put("c", b"x" * 5)  # evicts "a" (6) and keeps b + c = 9
    assert (cache.get("a"), cache.size) == (None, 9)
    value, hit = cache.get_or_build("big", lambda: b"x" * 11)
    assert (value, hit) == (b"x" * 11, False)
    assert cache.get("big") is None and cache.size == 9
    cache.put("b", b"x" * 20)  # replacing with an oversized value drops the old one too
    assert cache.get("b") is None and cache.size == 5


def test_get_or_build_counts_hits_and_misses_and_clear_empties() -> None:
    cache: BoundedLRU[int] = BoundedLRU(4)
    assert cache.get_or_build("k", lambda: 1) == (1, False)
    assert cache.get_or_build("k", lambda: 2) == (1, True)
    assert (cache.hits, cache.misses) == (1, 1)
    cache.clear()
    assert (len(cache), cache.size, cache.get("k")) == (0, 0, None)


def test_two_threads_asking_for_one_missing_key_build_it_once() -> None:
    cache: BoundedLRU[int] = BoundedLRU(4)
    started, release = threading.Event(), threading.Event()
    builds: list[int] = []

    def build() -> int:
        builds.append(1)
        started.set()
        assert release.wait(30), "the test did not release the build"
        return 42

    results: list[tuple[int, bool]] = []
    first = threading.Thread(target=lambda: results.append(cache.get_or_build("k", build)))
    first.start()
    assert started.wait(30), "the first build did not start"
    second = threading.Thread(target=lambda: results.append(cache.get_or_build("k", build)))
    second.start()
    release.set()
    first.join(30)
    second.join(30)
    assert not first.is_alive() and not second.is_alive()
    assert builds == [1]
    assert sorted(results) == [(42, False), (42, True)]
