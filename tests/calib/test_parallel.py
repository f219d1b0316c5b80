"""calib.parallel.run_chunked: every index done exactly once, whatever the thread count.

The reference is a plain count: each kernel call adds one to the entries of
its chunk, so an index skipped or done twice shows as a 0 or a 2.
"""

from __future__ import annotations

import os
import threading
import time

import numba as nb
import numpy as np
import pytest

from calib import parallel
from calib.parallel import run_chunked, threads


@nb.njit(nogil=True, parallel=True)
def _count(start: int, stop: int, counts: np.ndarray) -> None:
    for i in nb.prange(start, stop):
        counts[i] += 1


class Rendezvous:
    """Holds a kernel call until ``threads`` different threads have entered the kernel, so a
    test sees a helper take a chunk by an event, not by sleeping and hoping it woke.

    Bounded: after ``timeout`` s in all nobody waits any more, and ``met`` says False.
    """

    def __init__(self, threads: int, timeout: float = 30.0) -> None:
        self.threads = threads
        self.seen: set[int] = set()
        self._all_in = threading.Event()
        self._lock = threading.Lock()
        self._deadline = time.monotonic() + timeout

    def enter(self) -> None:
        with self._lock:
            self.seen.add(threading.get_ident())
            if len(self.seen) >= self.threads:
                self._all_in.set()
        self._all_in.wait(max(0.0, self._deadline - time.monotonic()))

    @property
    def met(self) -> bool:
        return self._all_in.is_set()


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


def test_a_thread_safe_layer_is_chosen_where_one_loads() -> None:
    # This machine has OpenMP (libgomp); numba would otherwise be free to pick workqueue.
    from calib import parallel

    counts = np.zeros(10, dtype=np.int64)
    run_chunked(_count, 10, (counts,), 3)
    assert parallel.THREADSAFE
    assert nb.threading_layer() in ("tbb", "omp")


# Run in a child with the workqueue layer forced: concurrent table and point calls
# from four threads must equal the same calls made one after another, and numba
# must not report concurrent access (which it does while leaving work undone).
_WORKQUEUE_CHILD = """
import threading
import numpy as np
from calib import Intrinsics, make_model, undistort_points
from calib import parallel
from calib.maps import build_maps, remap_image

assert not parallel.THREADSAFE
K = Intrinsics(alpha=900.0, gamma=0.0, beta=905.0, u0=639.5, v0=479.5)
lens = make_model("piecewise", {"f1": 0.97, "d1": -0.08, "f2": 0.90}, r2=1.0)
pixels = np.random.default_rng(0).uniform(0, 1280, (200_000, 2))
image = np.random.default_rng(1).integers(0, 256, (960, 1280, 3), dtype=np.uint8)

def work():
    t = build_maps(K, lens, (1280, 960), alpha=0.0, map_type="float32")
    return t.map1, t.map2, undistort_points(pixels, K, lens), remap_image(image, t)

expected = work()
results = [None] * 4
def run(i):
    results[i] = [work() for _ in range(3)]
threads = [threading.Thread(target=run, args=(i,)) for i in range(4)]
for t in threads:
    t.start()
for t in threads:
    t.join()
for per_thread in results:
    for got in per_thread:
        for a, b in zip(got, expected):
            np.testing.assert_array_equal(a, b)
print("ok")
"""


def test_concurrent_calls_are_correct_on_the_workqueue_layer() -> None:
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_THREADING_LAYER": "workqueue", "NUMBA_NUM_THREADS": "2"}
    done = subprocess.run(
        [sys.executable, "-c", _WORKQUEUE_CHILD],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"
    assert "Concurrent access" not in done.stderr, done.stderr


def test_a_kernel_without_numba_is_shared_out_without_the_workqueue_lock(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # On the workqueue layer every numba launch holds one process-wide lock. A
    # kernel that runs no numba code (remap_image's bands, run by OpenCV) must
    # not queue behind it: here the lock is held for the whole call, which must
    # still finish, with every row done once, in chunks, on more than one thread
    # where there are two.
    monkeypatch.setattr(parallel, "THREADSAFE", False)
    done = np.zeros(1000, np.int64)
    both = Rendezvous(min(2, parallel.threads()))

    def kernel(start: int, stop: int, out: np.ndarray) -> None:
        out[start:stop] += 1
        both.enter()  # the caller's chunk waits until a helper has one too

    finished = threading.Event()

    def call() -> None:
        parallel.run_chunked(kernel, 1000, (done,), 50, compiled=False)
        finished.set()

    with parallel.LAUNCH_LOCK:
        caller = threading.Thread(target=call)
        caller.start()
        assert finished.wait(timeout=60), "the call waited for the workqueue lock"
    caller.join()
    assert (done == 1).all()
    assert both.met, f"the kernel ran on {len(both.seen)} thread(s) of {both.threads}"


@pytest.mark.parametrize("caller_cpu", [0, 1])
def test_helpers_run_off_the_callers_cpu(monkeypatch: pytest.MonkeyPatch, caller_cpu: int) -> None:
    # The caller's CPU is what sched_getcpu says at the call; here it says
    # caller_cpu. Every chunk a helper runs is then restricted to the other
    # CPUs the caller may use (all of them where it may use only one), and
    # the caller's own affinity is left as it was.
    if not hasattr(os, "sched_setaffinity"):
        pytest.fail("Linux-only behaviour tested on a platform without sched_setaffinity")
    monkeypatch.setattr(parallel, "_SCHED_GETCPU", lambda: caller_cpu)
    allowed = os.sched_getaffinity(0)
    expected = (allowed - {caller_cpu}) or allowed
    caller = threading.get_ident()
    seen: list[tuple[int, frozenset[int]]] = []
    both = Rendezvous(2)

    def kernel(start: int, stop: int) -> None:
        seen.append((threading.get_ident(), frozenset(os.sched_getaffinity(0))))
        both.enter()  # the caller's chunk waits until a helper has one too

    before = threads()
    nb.set_num_threads(min(2, nb.config.NUMBA_NUM_THREADS))
    try:
        if threads() < 2:
            pytest.fail("needs numba's thread count >= 2 (NUMBA_NUM_THREADS)")
        run_chunked(kernel, 40, (), 1)
    finally:
        nb.set_num_threads(before)
    assert both.met, "no helper took a chunk"
    helper_cpus = {cpus for ident, cpus in seen if ident != caller}
    assert helper_cpus == {frozenset(expected)}  # a helper ran, and only there
    assert os.sched_getaffinity(0) == allowed
