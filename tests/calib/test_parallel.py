"""calib.parallel.run_chunked: every index done exactly once, whatever the thread count.

The reference is a plain count: each kernel call adds one to the entries of
its chunk, so an index skipped or done twice shows as a 0 or a 2.
"""

from __future__ import annotations

import threading

import numba as nb
import numpy as np
import pytest

from calib.parallel import run_chunked, threads


@nb.njit(nogil=True, parallel=True)
def _count(start: int, stop: int, counts: np.ndarray) -> None:
    for i in nb.prange(start, stop):
        counts[i] += 1


@pytest.mark.parametrize("n_threads", [1, 2, 3])
@pytest.mark.parametrize(("total", "chunk"), [(1, 1), (10, 3), (1000, 7), (1000, 1000), (5, 100)])
def test_every_index_once(n_threads: int, total: int, chunk: int) -> None:
    before = threads()
    nb.set_num_threads(min(n_threads, nb.config.NUMBA_NUM_THREADS))
    try:
        counts = np.zeros(total, dtype=np.int64)
        run_chunked(_count, total, (counts,), chunk)
        np.testing.assert_array_equal(counts, np.ones(total, dtype=np.int64))
    finally:
        nb.set_num_threads(before)
    assert threads() == before  # the caller's thread count is restored


def test_concurrent_callers_do_not_mix_their_chunks() -> None:
    # Calls from several threads at once (the service's thread pool) each get
    # all of their own indices, once.
    arrays = [np.zeros(5000, dtype=np.int64) for _ in range(4)]

    def call(counts: np.ndarray) -> None:
        for _ in range(5):
            run_chunked(_count, counts.size, (counts,), 64)

    workers = [threading.Thread(target=call, args=(a,)) for a in arrays]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    for counts in arrays:
        np.testing.assert_array_equal(counts, np.full(counts.size, 5))


@pytest.mark.parametrize("failing", [0, 3, 9])
def test_an_error_in_any_chunk_is_raised(failing: int) -> None:
    # Whichever thread runs the failing chunk, the caller gets the exception.
    def kernel(start: int, stop: int) -> None:
        if start == failing * 10:
            raise ValueError(f"chunk at {start}")

    with pytest.raises(ValueError, match=f"chunk at {failing * 10}"):
        run_chunked(kernel, 100, (), 10)
