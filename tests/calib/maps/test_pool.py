"""Tests of calib.maps.pool: buffers are reused only when nothing refers to them, within the limit."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from calib import Intrinsics, make_model
from calib.maps import TABLE_POOL, build_maps
from calib.maps.pool import BufferPool

MB = 1 << 20


def address(a: np.ndarray) -> int:
    return int(a.__array_interface__["data"][0])


def test_a_dropped_buffer_is_handed_out_again() -> None:
    pool = BufferPool(limit=16 * MB)
    a = pool.empty((512, 1024), np.float32)
    where = address(a)
    del a
    b = pool.empty((1024, 512, 2), np.int16)  # same bytes, another shape and dtype
    assert address(b) == where and b.shape == (1024, 512, 2) and b.dtype == np.int16
    assert (pool.allocated, pool.reused) == (1, 1)


@pytest.mark.parametrize("keep", ["array", "view", "memoryview"])
def test_a_buffer_in_use_is_not_handed_out(keep: str) -> None:
    pool = BufferPool(limit=16 * MB)
    a = pool.empty((512, 1024), np.float32)
    a[:] = 7.0
    kept: object = a if keep == "array" else a[10:20, ::3] if keep == "view" else memoryview(a)
    del a
    b = pool.empty((512, 1024), np.float32)
    b[:] = -1.0
    assert not np.may_share_memory(np.asarray(kept), b)
    assert (np.asarray(kept) == 7.0).all()
    assert pool.reused == 0


def test_the_pool_holds_at_most_its_limit() -> None:
    pool = BufferPool(limit=5 * MB)
    kept = [pool.empty((MB,), np.uint8) for _ in range(8)]  # all in use
    assert pool.held_bytes <= 5 * MB
    for k, a in enumerate(kept):  # forgotten buffers stay valid as ordinary arrays
        a[:] = k
    assert all((a == k).all() for k, a in enumerate(kept))
    del kept
    assert pool.idle_bytes() <= 5 * MB
    pool.limit = 2 * MB
    assert pool.held_bytes <= 2 * MB
    pool.clear()
    assert pool.held_bytes == 0 and pool.idle_bytes() == 0


def test_small_buffers_and_a_pool_turned_off_are_plain_arrays() -> None:
    pool = BufferPool(limit=16 * MB)
    small = pool.empty((100,), np.float64)
    off = BufferPool(limit=0)
    big = off.empty((4 * MB,), np.uint8)
    assert small.base is None and big.base is None
    assert pool.held_bytes == 0 and off.held_bytes == 0
    with pytest.raises(ValueError, match="limit"):
        BufferPool(limit=-1)


def test_concurrent_users_never_share_a_buffer() -> None:
    pool = BufferPool(limit=8 * MB)
    errors: list[str] = []

    def user(k: int) -> None:
        for _ in range(40):
            a = pool.empty((MB,), np.uint8)
            a[:] = k
            time.sleep(0.0005)
            if not (a == k).all():
                errors.append(f"user {k} saw another user's writes")
            del a

    threads = [threading.Thread(target=user, args=(k,)) for k in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert pool.reused > 0


def test_tables_built_into_reused_memory_are_the_same_tables() -> None:
    # Reference: the same tables built with the pool off (fresh memory).
    K = Intrinsics(520.0, 0.0, 515.0, 322.3, 236.8)
    model = make_model("piecewise", {"f1": 0.97, "d1": -0.09, "f2": 0.89}, r2=0.8)
    limit = TABLE_POOL.limit
    try:
        TABLE_POOL.limit = 0
        reference = build_maps(K, model, (640, 480), alpha=0.3, map_type="fixed16")
        TABLE_POOL.limit = 64 * MB
        first = build_maps(K, model, (640, 480), alpha=0.3, map_type="fixed16")
        first.map1[:] = 0  # scribble, then drop: the next build writes every entry anew
        first.map2[:] = 0
        del first
        reused = TABLE_POOL.reused
        again = build_maps(K, model, (640, 480), alpha=0.3, map_type="fixed16")
        assert TABLE_POOL.reused > reused
        other = build_maps(K, model, (640, 480), alpha=0.3, map_type="fixed16")
        assert not np.may_share_memory(again.map1, other.map1)
        for tables in (again, other):
            assert np.array_equal(tables.map1, reference.map1)
            assert np.array_equal(tables.map2, reference.map2)
    finally:
        TABLE_POOL.limit = limit
