"""Calibration jobs: run in a pool of worker processes, never in a request.

The request stores the inputs and queues the job (:meth:`Store.create_calibration`);
:class:`JobRunner` hands its id to a worker process, which reads the inputs
back from the database, detects corners (stored per image and pattern, so a
refit or a retry does not detect again), calibrates, and writes progress and
the result through its own :class:`~service.store.Store`. The new profile
version and the job's success are one transaction.

Each server process registers itself and keeps a heartbeat; a job whose server
stopped (crashed, killed, restarted) is marked failed as interrupted by the
next server to look, and ``retry`` queues it again from the stored inputs.
"""

from __future__ import annotations

import functools
import logging
import math
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from sqlalchemy.exc import SQLAlchemyError

from calib.calibrate import MIN_VIEWS, calibrate, views_from_detections
from calib.detect import Detection, decode_image, detect_corners, parse_pattern
from calib.errors import CalibError, CalibrationError, InvalidInputError
from calib.pointsfile import parse_points
from service.settings import Settings
from service.store import FAILED, INTERRUPTED, LIVE_STATES, Store, StoredInput

log = logging.getLogger(__name__)

#: Share of the progress fraction spent detecting corners (the rest is fitting).
DETECT_SHARE = 0.3
#: Seconds between progress writes of the fitting stage.
PROGRESS_INTERVAL = 0.25


def json_safe(value: Any) -> Any:
    """A JSON-ready copy: numpy scalars/arrays to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist"):
        return json_safe(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return value


def set_decoder_limit(max_pixels: int) -> None:
    """Tell OpenCV's image decoders the largest image they may allocate."""
    os.environ["OPENCV_IO_MAX_IMAGE_PIXELS"] = str(int(max_pixels))


# -- the worker process side -------------------------------------------------------
_worker_store: Store | None = None
#: The server process that started this worker (None outside a worker).
_server_pid: int | None = None
#: Set by an HTTP worker of `undistort serve --workers N` for its job workers: the
#: supervisor's pid. A job worker also ends when the supervisor is gone, without
#: waiting for its HTTP worker to notice (up to a poll interval later).
SUPERVISOR_ENV = "UNDISTORT_SUPERVISOR_PID"


def _init_worker(url: str, max_pixels: int) -> None:
    global _worker_store, _server_pid
    set_decoder_limit(max_pixels)
    _worker_store = Store(url)
    _server_pid = os.getppid()
    threading.Thread(target=exit_with_parent, args=(_server_pid,), daemon=True).start()


def exit_with_parent(parent: int, interval: float = 1.0) -> None:
    """Poll (in a daemon thread) and end this process once ``parent`` is gone."""
    while True:
        time.sleep(interval)
        _exit_if_orphaned(parent)


def _parent_of(pid: int) -> int | None:
    """The parent pid of ``pid`` from /proc (None where it cannot be read)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            stat = fh.read()
    except OSError:
        return None
    return int(stat.rsplit(")", 1)[1].split()[1])  # the name (field 2) may hold spaces


def _supervisor_gone() -> bool:
    """In an HTTP worker of `serve --workers N`: whether its supervisor was killed."""
    supervisor = int(os.environ.get(SUPERVISOR_ENV) or 0)
    return bool(supervisor) and os.getppid() != supervisor


def _exit_if_orphaned(parent: int | None) -> None:
    """End this worker now if its server is gone (killed): its job is interrupted anyway.

    "Gone" is seen as re-parenting (a killed process may linger as a zombie):
    this process's parent changed, or, under a supervisor, the parent's parent did.
    """
    if parent is None:
        return
    if os.getppid() != parent:
        os._exit(3)
    supervisor = int(os.environ.get(SUPERVISOR_ENV) or 0)
    if supervisor and parent != supervisor and _parent_of(parent) not in (None, supervisor):
        os._exit(3)


def _run_in_worker(cid: str, server_id: str) -> str:
    assert _worker_store is not None, "worker not initialised"
    return run_calibration(_worker_store, cid, server_id)


def run_calibration(store: Store, cid: str, server_id: str) -> str:
    """Run one queued calibration to the end; returns its final status.

    Library errors (bad images, no board found, a fit that failed) make the
    job fail with their message; the store keeps the inputs for a retry.
    """
    if not store.claim(cid, server_id):
        return "skipped"
    try:
        job = store.get_calibration(cid)
        inputs = store.load_inputs(cid)
        views, image_size, detections = _views(store, cid, job.options, job.input_kind, inputs)
        result = _fit(store, cid, views, image_size, job.options)
        best = getattr(result, "best", result)
        document = best.to_profile().to_json()
        summary = json_safe(result.to_dict())
        if detections is not None:
            summary["detections"] = detections
        _exit_if_orphaned(_server_pid)  # a killed server's job must not succeed after it
        version = store.succeed(cid, summary, document)
        return "succeeded" if version is not None else "dropped"
    except CalibError as exc:
        store.fail(cid, str(exc))
        return FAILED
    except Exception as exc:  # a bug: keep the worker alive and say what happened
        log.exception("calibration %s crashed", cid)
        store.fail(cid, f"internal error: {type(exc).__name__}: {exc}")
        return FAILED


def _report(
    store: Store,
    cid: str,
    stage: str,
    done: int | None = None,
    total: int | None = None,
    fraction: float | None = None,
) -> None:
    """Write progress, best effort: a database outage must not end a running job."""
    try:
        store.set_progress(cid, stage, done, total, fraction)
    except SQLAlchemyError as exc:
        log.warning("calibration %s: progress not recorded: %s", cid, type(exc).__name__)


def _views(
    store: Store, cid: str, options: dict[str, Any], kind: str, inputs: list[StoredInput]
) -> tuple[list[Any], tuple[int, int], list[dict[str, Any]] | None]:
    if kind == "points":
        _report(store, cid, "reading points", 0, 0, 0.0)
        points = parse_points(inputs[0].data or b"", inputs[0].name)
        return list(points.views), points.image_size, None

    pattern_text = str(options["pattern"])
    pattern = parse_pattern(pattern_text)
    total = len(inputs)
    _report(store, cid, "detecting corners", 0, total, 0.0)
    detections = []
    for i, item in enumerate(inputs):
        cached = store.get_detection(item.sha256, pattern_text)
        if cached is not None:
            det = Detection.from_dict(cached)
        else:
            det = detect_corners(decode_image(item.data or b"", item.name), pattern, item.name)
            store.put_detection(item.sha256, pattern_text, json_safe(det.to_dict()))
        detections.append(det)
        _report(store, cid, "detecting corners", i + 1, total, DETECT_SHARE * (i + 1) / total)
    sizes = sorted({tuple(d.image_size) for d in detections})
    if len(sizes) > 1:
        raise InvalidInputError(
            f"images of different sizes {sizes}: one calibration needs one size"
        )
    views = views_from_detections(detections, pattern, float(options["square_size"]))
    if len(views) < MIN_VIEWS:
        rejected = "; ".join(f"{d.name}: {d.reason}" for d in detections if not d.ok)
        raise CalibrationError(
            f"need at least {MIN_VIEWS} images with the {pattern_text} board found, got "
            f"{len(views)} of {total}" + (f" (rejected: {rejected})" if rejected else "")
        )
    summary = [{"name": d.name, "ok": bool(d.ok), "reason": d.reason} for d in detections]
    return views, sizes[0], summary  # type: ignore[return-value]


def _fit(
    store: Store, cid: str, views: list[Any], image_size: tuple[int, int], options: dict[str, Any]
) -> Any:
    start = DETECT_SHARE if options.get("pattern") else 0.0
    last = [0.0]

    def progress(stage: str, fraction: float) -> None:
        now = time.monotonic()
        if now - last[0] >= PROGRESS_INTERVAL:
            last[0] = now
            f = start + (1.0 - start) * min(max(float(fraction), 0.0), 1.0)
            _report(store, cid, stage[:32], fraction=f)

    _report(store, cid, "fitting", fraction=start)
    return calibrate(
        views,
        image_size,
        str(options.get("model", "piecewise")),
        segments=int(options.get("segments", 2)),
        progress=progress,
    )


# -- the server side -------------------------------------------------------------------
class JobRunner:
    """The process pool of one server, its heartbeat, and the interrupted-job sweep."""

    def __init__(self, store: Store, settings: Settings) -> None:
        self.store = store
        self.settings = settings
        self.server_id = ""
        self._pool: ProcessPoolExecutor | None = None
        self._pool_lock = threading.Lock()
        self._stop = threading.Event()
        self._heart: threading.Thread | None = None
        self._futures: dict[str, Future[str]] = {}
        #: Jobs that ended failed while the database was down: cid -> reason.
        self._unrecorded: dict[str, str] = {}
        self.on_finish: Callable[[str, str], None] | None = None

    @property
    def stale_after(self) -> float:
        return 3.0 * self.settings.heartbeat_seconds

    def start(self) -> None:
        self.server_id = self.store.register_server()
        for cid in self.store.fail_interrupted(self.stale_after):
            log.warning("calibration %s was interrupted by a restart; marked failed", cid)
        self._heart = threading.Thread(
            target=self._heartbeat, name="undistort-heartbeat", daemon=True
        )
        self._heart.start()

    def _ensure_pool(self) -> ProcessPoolExecutor:
        with self._pool_lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    max_workers=self.settings.job_workers,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=_init_worker,
                    initargs=(self.store.url, self.settings.max_image_pixels),
                )
            return self._pool

    def submit(self, cid: str) -> None:
        """Hand a queued job to the pool (returns at once)."""
        try:
            future = self._ensure_pool().submit(_run_in_worker, cid, self.server_id)
        except BrokenProcessPool:
            with self._pool_lock:
                self._pool = None
            future = self._ensure_pool().submit(_run_in_worker, cid, self.server_id)
        self._futures[cid] = future
        future.add_done_callback(functools.partial(self._done, cid))

    def _done(self, cid: str, future: Future[str]) -> None:
        self._futures.pop(cid, None)
        if future.cancelled():
            return
        exc = future.exception()
        status = "failed" if exc is not None else future.result()
        if exc is not None:
            if isinstance(exc, BrokenProcessPool):
                if _supervisor_gone():
                    # The server was killed and its job workers ended with it:
                    # record nothing (the job reads interrupted after a restart).
                    os._exit(3)
                with self._pool_lock:
                    self._pool = None
                # stop() terminates the workers itself: that is an interruption
                # (retryable), not a crash, and this callback runs before stop()
                # gets to mark the job.
                reason = (
                    INTERRUPTED
                    if self._stop.is_set()
                    else f"the worker process died: {type(exc).__name__}: {exc}"
                )
            else:  # the worker could not record the job's end (database down)
                reason = f"internal error: the outcome was not recorded: {type(exc).__name__}"
            self._record_failure(cid, reason)
        if self.on_finish is not None:
            self.on_finish(cid, status)

    def _record_failure(self, cid: str, reason: str) -> None:
        """Mark a job failed now, or at the next heartbeat if the database is down."""
        try:
            self.store.fail(cid, reason)
            self._unrecorded.pop(cid, None)
        except SQLAlchemyError:
            log.warning("calibration %s failed; recording it when the database is back", cid)
            self._unrecorded[cid] = reason

    def _heartbeat(self) -> None:
        while not self._stop.wait(self.settings.heartbeat_seconds):
            try:
                self.store.heartbeat(self.server_id)
                self.store.fail_interrupted(self.stale_after)
            except Exception as exc:  # database down: try again next beat
                log.warning("heartbeat failed: %s", exc)
                continue
            for cid, reason in list(self._unrecorded.items()):
                self._record_failure(cid, reason)

    def pending(self) -> int:
        return len(self._futures)

    def stop(self) -> None:
        """Stop the heartbeat and the workers; jobs still live here become interrupted."""
        self._stop.set()
        live = list(self._futures)
        with self._pool_lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
        if self.server_id:
            try:
                for cid in live:
                    job = self.store.get_calibration(cid)
                    if job.status in LIVE_STATES:
                        self.store.fail(cid, INTERRUPTED)
                self.store.unregister_server(self.server_id)
            except Exception as exc:
                log.warning("could not record shutdown: %s", exc)
