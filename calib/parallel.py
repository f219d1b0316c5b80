"""Work sharing: chunks of rows (or points) taken by whichever thread is free, and a bounded map.

:func:`map_bounded` runs independent calls (one image's detection each) on a few
threads with a bounded number under way; the rest of this module is the kernels'
chunked sharing.

numba's ``prange`` splits a loop into one equal share per thread up front and
ends in a barrier, so on a busy machine the call lasts as long as the most
delayed thread: a thread that the operating system schedules a time slice
late makes the whole table wait for it, and two threads were often slower
than one (docs/benchmarks.md, "What the kernels' profile found"). Here the calling thread works through the chunks itself, helper
threads (a fixed pool) take chunks too when they get a core, and the call
waits only for chunks a helper has actually started; a helper that has not
woken up by then finds nothing left and does nothing.

For each call the helpers run on CPUs other than the caller's
(:func:`_elsewhere`). Linux wakes a thread on the CPU of the thread that woke
it when no CPU is idle, so beside a CPU-bound process (one CPU spinning, the
caller on the other) the helper queued behind the caller and did little: the
tables took about what one thread takes. Kept off the caller's CPU the helper
shares the spinner's, where a thread just woken runs first.

Kernels take the chunk's ``(start, stop)`` as their first two arguments and
release the GIL for their work: numba functions compiled with ``nogil=True``, or
a function that hands its chunk to OpenCV (``calib.maps.remap_image``'s bands,
``compiled=False``).
The numba kernels are written as ``prange(start, stop)`` loops compiled with
``parallel=True`` and run on one numba thread per calling thread (numba's thread
count is per thread): numba compiles a parallel loop body about twice as fast as
the same plain loop (measured on the table and point kernels), and the work
sharing is done here.

Threading layers: numba's ``workqueue`` layer (the one it falls back to where
neither TBB nor OpenMP loads, e.g. a slim container without libgomp) must not
be entered by two threads at once: it prints "Concurrent access has been
detected" and leaves chunks undone, so tables come out wrong. At import this
module asks numba for a thread-safe layer whenever one loads; where none does
(or ``NUMBA_THREADING_LAYER`` names ``workqueue``), every numba kernel call takes
one process-wide lock and runs on the calling thread with all of numba's threads,
so concurrent callers queue instead of corrupting each other. A kernel that runs
no numba code (``run_chunked(..., compiled=False)``) is shared out as usual.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import itertools
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from typing import Any

import numba as nb

_SAFE_LAYERS = ("tbb", "omp", "threadsafe")


def _choose_threading_layer() -> bool:
    """Ask numba for a thread-safe layer where one loads; True if kernels may run concurrently.

    An explicit ``NUMBA_THREADING_LAYER`` is respected. Must run before the first
    parallel kernel launch (numba reads the setting then), hence at import.
    """
    chosen = os.environ.get("NUMBA_THREADING_LAYER", "").strip().lower()
    if chosen and chosen != "default":
        return chosen in _SAFE_LAYERS
    for pool in ("tbbpool", "omppool"):
        try:
            importlib.import_module(f"numba.np.ufunc.{pool}")
        except (ImportError, OSError):
            continue
        nb.config.THREADING_LAYER = "threadsafe"  # type: ignore[attr-defined]
        return True
    return False


#: True where kernels may be launched from several threads at once (TBB or OpenMP).
THREADSAFE = _choose_threading_layer()
#: Held around every launch where it is not (the workqueue layer).
LAUNCH_LOCK = threading.Lock()


_POOL: ThreadPoolExecutor | None = None
_POOL_SIZE = 0
_POOL_LOCK = threading.Lock()


def threads() -> int:
    """The number of threads a kernel call uses: numba's thread count (``NUMBA_NUM_THREADS``)."""
    return max(1, int(nb.get_num_threads()))


def _current_cpu() -> Callable[[], int] | None:
    """The ``sched_getcpu`` of libc (the CPU the calling thread runs on), where there is one."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    try:
        getcpu = ctypes.CDLL(None).sched_getcpu
    except (OSError, AttributeError):
        return None
    getcpu.restype, getcpu.argtypes = ctypes.c_int, []
    return getcpu


_SCHED_GETCPU = _current_cpu()


def _elsewhere() -> set[int] | None:
    """The CPUs the calling thread may use other than the one it is on.

    All it may use when it has only one; None where the platform cannot say.
    """
    if _SCHED_GETCPU is None:
        return None
    allowed = os.sched_getaffinity(0)
    return allowed - {_SCHED_GETCPU()} or allowed


def _run_on(cpus: set[int] | None) -> None:
    """Keep the calling thread on ``cpus`` (None: leave it where it may run)."""
    if cpus is not None:
        # OSError: a CPU taken away meanwhile (a cpuset change); the thread runs anywhere.
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, cpus)


def _helpers(count: int) -> ThreadPoolExecutor:
    global _POOL, _POOL_SIZE
    with _POOL_LOCK:
        if _POOL is None or count > _POOL_SIZE:
            if _POOL is not None:
                _POOL.shutdown(wait=False)
            _POOL = ThreadPoolExecutor(
                max_workers=count, thread_name_prefix="calib-kernel", initializer=_one_thread
            )
            _POOL_SIZE = count
        return _POOL


def _one_thread() -> None:
    nb.set_num_threads(1)


def _forget_pool() -> None:
    """In a forked child the pool's threads do not exist: start a new pool when needed."""
    global _POOL, _POOL_SIZE
    _POOL, _POOL_SIZE = None, 0


os.register_at_fork(after_in_child=_forget_pool)


class _Chunks:
    """The chunks of one call: claimed one at a time; helpers' chunks counted while in flight."""

    def __init__(self, total: int, size: int, args: tuple[Any, ...]) -> None:
        self.total = total
        self.size = size
        self._args: tuple[Any, ...] | None = args
        self._next = itertools.count()
        self._lock = threading.Condition()
        self._in_flight = 0
        self.error: BaseException | None = None

    def claim(self, helper: bool) -> tuple[int, int, tuple[Any, ...]] | None:
        """The next chunk ``(start, stop, args)``, or None when there is none left."""
        with self._lock:
            start = next(self._next) * self.size
            if start >= self.total or self._args is None:
                return None
            if helper:
                self._in_flight += 1
            return start, min(start + self.size, self.total), self._args

    def done(self, error: BaseException | None) -> None:
        with self._lock:
            self._in_flight -= 1
            if error is not None and self.error is None:
                self.error = error
            self._lock.notify_all()

    def close(self) -> None:
        """No more chunks are handed out (after the last one, or when the caller failed)."""
        with self._lock:
            self.total = 0
            self._args = None

    def wait(self) -> None:
        with self._lock:
            while self._in_flight:
                self._lock.wait()


def run_chunked(
    kernel: Callable[..., None],
    total: int,
    args: tuple[Any, ...],
    chunk: int,
    *,
    compiled: bool = True,
) -> None:
    """Run ``kernel(start, stop, *args)`` over ``[0, total)`` in chunks of ``chunk``.

    With one thread (or one chunk) the kernel runs once on the calling thread.
    An exception in a helper's chunk is raised here, after the other chunks.
    ``compiled=False`` is for a kernel that runs no numba code (it hands its
    chunk to OpenCV): it is shared out on every threading layer, without the
    workqueue layer's process-wide lock.
    """
    if compiled and not THREADSAFE:
        with LAUNCH_LOCK:  # one launch at a time; numba's own threads share the loop
            kernel(0, total, *args)
        return
    n_threads = threads()
    if n_threads == 1 or total <= chunk:
        _on_this_thread(kernel, 0, total, args)
        return
    chunks = _Chunks(total, chunk, args)
    cpus = _elsewhere()

    def helper() -> None:
        _run_on(cpus)
        # The arguments (the caller's arrays) come with each chunk and are let go
        # before the chunk is reported done: a helper still queued, or on its way
        # out, holds no reference to them once the call has returned (the table
        # pool reuses a buffer only when nothing refers to it).
        while (work := chunks.claim(helper=True)) is not None:
            error = None
            try:
                kernel(work[0], work[1], *work[2])
            except BaseException as exc:  # re-raised by the caller below
                error = exc
            work = None
            chunks.done(error)

    pool = _helpers(n_threads - 1)
    for _ in range(min(n_threads - 1, -(-total // chunk) - 1)):
        pool.submit(helper)
    nb.set_num_threads(1)
    try:
        while (span := chunks.claim(helper=False)) is not None:
            kernel(span[0], span[1], *args)
    finally:
        nb.set_num_threads(n_threads)
        chunks.close()
        chunks.wait()  # no helper writes after the call returns (or raises)
    if chunks.error is not None:
        raise chunks.error


def _on_this_thread(
    kernel: Callable[..., None], start: int, stop: int, args: tuple[Any, ...]
) -> None:
    """``kernel(start, stop, *args)`` on one numba thread (the calling one)."""
    n_threads = nb.get_num_threads()
    nb.set_num_threads(1)
    try:
        kernel(start, stop, *args)
    finally:
        nb.set_num_threads(n_threads)


def cores() -> int:
    """The CPUs this process may run on (its affinity), at least 1."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def map_bounded(
    fn: Callable[[Any], Any], items: Sequence[Any], workers: int | None = None
) -> Iterator[tuple[int, Any]]:
    """``(index, fn(item))`` for every item, in the order they finish, on ``workers`` threads.

    At most ``workers`` calls are under way at once and a new one starts only when
    one has finished, so what a call holds (a decoded image) is held by at most
    ``workers`` calls at a time. For work that releases the GIL (OpenCV). With one
    worker (or one item) the calls run on the calling thread, in order. The first
    exception of a call is raised here; the calls not yet started are not started.

    Args:
        fn: the call, one item at a time.
        items: its inputs.
        workers: threads (default :func:`cores`).
    """
    n = len(items)
    count = min(n, workers or cores())
    if count <= 1:
        for i, item in enumerate(items):
            yield i, fn(item)
        return
    with ThreadPoolExecutor(max_workers=count, thread_name_prefix="calib-map") as pool:
        pending: dict[Future[Any], int] = {}
        queue = iter(enumerate(items))
        try:
            for i, item in itertools.islice(queue, count):
                pending[pool.submit(fn, item)] = i
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    index = pending.pop(future)
                    result = future.result()
                    for i, item in itertools.islice(queue, 1):
                        pending[pool.submit(fn, item)] = i
                    yield index, result
        finally:
            for future in pending:
                future.cancel()
