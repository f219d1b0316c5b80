"""Jobs: queued in the database, run by worker processes of any server.

Two kinds share the one queue: calibrations (a new profile version) and
verifications too large to answer at once (a stored drift check); the claim
names the kind, and :data:`RUNNERS` the function its worker runs.

The request stores the inputs and queues the job (:meth:`Store.create_calibration`).
Each server's :class:`JobRunner` keeps up to ``job_workers`` worker processes
busy: it claims the oldest queued job in the database under a lease
(:meth:`Store.claim_next`), hands it to an idle worker, and watches the worker.
The worker reads the inputs back from the database, detects the target (stored per
image and target, so a refit or a retry does not detect again), calibrates, and
writes progress and the result through its own :class:`~service.store.Store`,
each write conditional on its :class:`~service.store.Claim`; the new profile
version and the job's success are one transaction.

One worker process per running job, so one job can be stopped alone: when it
runs over ``job_timeout_seconds`` (it fails), when it was cancelled or its
camera deleted (seen at the next poll, on whichever server), or when the
server stops. The server's heartbeat renews the leases of its jobs; any server
puts a job whose lease ran out (its server died) back in the queue, and fails
it after ``job_max_attempts`` starts. A server stopping on SIGTERM puts its
running jobs back in the queue for another server (or itself, restarted).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from typing import Any

from sqlalchemy.exc import SQLAlchemyError

from calib.calibrate import calibrate, views_from_detections
from calib.detect import Detection, Target, decode_image, target_from_dict
from calib.errors import CalibError
from calib.jsonsafe import json_safe
from calib.pointsfile import parse_points
from calib.profile import Profile
from calib.quality import FAIL, PASS, QualityPolicy, Verdict
from calib.refine import MAX_NFEV
from calib.verify import verify, verify_detections
from service.errors import NotFoundError
from service.records import (
    CALIBRATION,
    FAILED,
    REJECTED,
    SUCCEEDED,
    VERIFICATION,
    Claim,
    StoredInput,
)
from service.settings import Settings
from service.store import Store

log = logging.getLogger(__name__)

#: Share of the progress fraction spent detecting corners (the rest is fitting).
DETECT_SHARE = 0.3
#: The same for a verification, whose fit (the poses only) is quick.
VERIFY_DETECT_SHARE = 0.9
#: Seconds between progress writes of the fitting stage.
PROGRESS_INTERVAL = 0.25
#: Seconds a stopped worker gets to exit after SIGTERM before it is killed.
STOP_GRACE = 5.0


def set_decoder_limit(max_pixels: int) -> None:
    """Tell OpenCV's image decoders the largest image they may allocate."""
    os.environ["OPENCV_IO_MAX_IMAGE_PIXELS"] = str(int(max_pixels))


# -- the worker process side -------------------------------------------------------
#: The server process that started this worker (None outside a worker).
_server_pid: int | None = None
#: Set by an HTTP worker of `undistort serve --workers N` for its job workers: the
#: supervisor's pid. A job worker also ends when the supervisor is gone, without
#: waiting for its HTTP worker to notice (up to a poll interval later).
SUPERVISOR_ENV = "UNDISTORT_SUPERVISOR_PID"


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
    """End this worker now if its server is gone (killed): its job is taken over anyway.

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


def worker_main(conn: Connection, url: str, max_pixels: int) -> None:
    """A job worker process: run the claims its server sends, one at a time, until None."""
    global _server_pid
    set_decoder_limit(max_pixels)
    store = Store(url)
    _server_pid = os.getppid()
    threading.Thread(target=exit_with_parent, args=(_server_pid,), daemon=True).start()
    while True:
        try:
            claim = conn.recv()
        except (EOFError, OSError):
            return
        if claim is None:
            return
        conn.send(run_job(store, claim))


def run_job(store: Store, claim: Claim) -> str:
    """Run one claimed job of any kind to the end; returns its final status.

    Library errors (bad images, no board found, a fit that failed) make the
    job fail with their message; the store keeps the inputs for a retry.
    """
    try:
        return RUNNERS[claim.kind](store, claim)
    except NotFoundError:
        return "dropped"  # deleted with its camera meanwhile
    except CalibError as exc:
        store.fail(claim, str(exc))
        return FAILED
    except Exception as exc:  # a bug: keep the worker alive and say what happened
        log.exception("%s %s crashed", claim.kind, claim.cid)
        store.fail(claim, f"internal error: {type(exc).__name__}: {exc}")
        return FAILED


def run_calibration(store: Store, claim: Claim) -> str:
    """Run one claimed calibration to the end (errors raised: :func:`run_job` records
    them); returns its final status."""
    job = store.get_job(claim.cid)
    inputs = store.load_inputs(claim.cid)
    views, image_size, detections = _views(store, claim, job.options, job.input_kind, inputs)
    result = _fit(store, claim, views, image_size, job.options)
    best = getattr(result, "best", result)
    document = best.to_profile().to_json()
    summary = json_safe(result.to_dict())
    if detections is not None:
        summary["detections"] = detections
    verdict = best.verdict or Verdict(PASS)
    summary["verdict"] = {"fit": best.name, **verdict.to_dict()}
    # The quality gate: a failed fit is stored for inspection, never activated.
    rejected = f"quality gate: {verdict.summary()}" if verdict.status == FAIL else None
    _exit_if_orphaned(_server_pid)  # a killed server's job must not succeed after it
    version = store.succeed(claim, summary, document, rejected=rejected)
    if version is None:
        return "dropped"
    return REJECTED if rejected else SUCCEEDED


def run_verification(store: Store, claim: Claim) -> str:
    """Run one claimed verification to the end; returns its final status.

    The same computation as ``POST /verify`` answers at once (:func:`calib.verify.verify`
    on the same detection), against the profile version named when it was queued.
    The check and the job's end are one transaction (:meth:`Store.succeed_verification`);
    a library error (no board found, a pose that cannot be fitted) is raised, and
    :func:`run_job` fails the job with its message: no check is stored.
    """
    job = store.get_job(claim.cid, kind=VERIFICATION)
    options = job.options
    record = store.get_profile(job.camera_id, int(options["profile_version"]))
    profile = Profile.from_json(record.document)
    inputs = store.load_inputs(claim.cid)
    threshold = float(options["max_rms_px"])
    if job.input_kind == "points":
        _report(store, claim, "reading points", 0, 0, 0.0)
        points = parse_points(inputs[0].data or b"", inputs[0].name)
        _report(store, claim, "fitting poses", fraction=0.5)
        result = verify(profile, list(points.views), points.image_size, threshold)
    else:
        target = target_from_dict(options)
        detections = _detections(store, claim, target, inputs, VERIFY_DETECT_SHARE)
        _report(store, claim, "fitting poses", fraction=VERIFY_DETECT_SHARE)
        result = verify_detections(profile, detections, target, threshold)
    _exit_if_orphaned(_server_pid)  # a killed server's job must not succeed after it
    if not store.succeed_verification(claim, json_safe(result.to_dict())):
        return "dropped"
    return SUCCEEDED


#: What a worker runs for a claim of each job kind.
RUNNERS: dict[str, Callable[[Store, Claim], str]] = {
    CALIBRATION: run_calibration,
    VERIFICATION: run_verification,
}


def _report(
    store: Store,
    claim: Claim,
    stage: str,
    done: int | None = None,
    total: int | None = None,
    fraction: float | None = None,
) -> None:
    """Write progress, best effort: a database outage must not end a running job."""
    try:
        store.set_progress(claim, stage, done, total, fraction)
    except SQLAlchemyError as exc:
        log.warning("calibration %s: progress not recorded: %s", claim.cid, type(exc).__name__)


def _views(
    store: Store, claim: Claim, options: dict[str, Any], kind: str, inputs: list[StoredInput]
) -> tuple[list[Any], tuple[int, int], list[dict[str, Any]] | None]:
    if kind == "points":
        _report(store, claim, "reading points", 0, 0, 0.0)
        points = parse_points(inputs[0].data or b"", inputs[0].name)
        return list(points.views), points.image_size, None

    target = target_from_dict(options)
    detections = _detections(store, claim, target, inputs, DETECT_SHARE)
    views, size = views_from_detections(detections, target)
    summary = [
        {
            "name": d.name,
            "ok": bool(d.ok),
            "points": None if d.corners is None else len(d.corners),
            "reason": d.reason,
        }
        for d in detections
    ]
    # Each view carries its image's hash: the quality gate names copies of one image.
    found = [
        item.sha256 for item, d in zip(inputs, detections, strict=True) if d.corners is not None
    ]
    views = [replace(v, sha256=sha) for v, sha in zip(views, found, strict=True)]
    return views, size, summary


def _detections(
    store: Store, claim: Claim, target: Target, inputs: list[StoredInput], share: float
) -> list[Detection]:
    """The target found in each stored image, reusing stored detections; the progress
    fraction goes from 0 to ``share`` over the images."""
    key = target.description
    total = len(inputs)
    _report(store, claim, "detecting corners", 0, total, 0.0)
    detections = []
    for i, item in enumerate(inputs):
        # A detection belongs to the image's content and the target; its name is
        # this upload's (the same bytes may have been uploaded under another name,
        # for another camera).
        cached = store.get_detection(item.sha256, key)
        if cached is not None:
            det = Detection.from_dict(cached, name=item.name)
        else:
            det = target.detect(decode_image(item.data or b"", item.name), item.name)
            store.put_detection(item.sha256, key, json_safe(det.to_dict(name=False)))
        detections.append(det)
        _report(store, claim, "detecting corners", i + 1, total, share * (i + 1) / total)
    return detections


def _fit(
    store: Store,
    claim: Claim,
    views: list[Any],
    image_size: tuple[int, int],
    options: dict[str, Any],
) -> Any:
    start = DETECT_SHARE if options.get("pattern") else 0.0
    last = [0.0]

    def progress(stage: str, fraction: float) -> None:
        now = time.monotonic()
        if now - last[0] >= PROGRESS_INTERVAL:
            last[0] = now
            f = start + (1.0 - start) * min(max(float(fraction), 0.0), 1.0)
            _report(store, claim, stage[:32], fraction=f)

    _report(store, claim, "fitting", fraction=start)
    return calibrate(
        views,
        image_size,
        str(options.get("model", "piecewise")),
        segments=int(options.get("segments", 2)),
        progress=progress,
        fix=options.get("fix") or (),
        outlier_rejection=bool(options.get("outlier_rejection", True)),
        max_nfev=int(options.get("max_nfev", MAX_NFEV)),
        quality=QualityPolicy().with_overrides(options.get("quality") or {}),
    )


# -- the server side -------------------------------------------------------------------
@dataclass
class _Worker:
    """One job worker process, the pipe it takes claims on, and the claim it runs."""

    proc: BaseProcess
    conn: Connection
    claim: Claim | None = None
    started: float = 0.0

    def kill(self) -> None:
        """End the process now (its job is abandoned: nothing of it is kept)."""
        self.proc.kill()
        self.proc.join(STOP_GRACE)
        self.conn.close()


def _stop_all(workers: list[_Worker]) -> None:
    """SIGTERM every worker, and SIGKILL those still there after :data:`STOP_GRACE`."""
    for worker in workers:
        worker.proc.terminate()
    deadline = time.monotonic() + STOP_GRACE
    for worker in workers:
        worker.proc.join(max(0.0, deadline - time.monotonic()))
    for worker in workers:
        worker.kill()


class JobRunner:
    """One server's job workers: it claims queued jobs, watches them, and keeps its leases.

    Two daemon threads: the dispatcher (claims jobs for idle workers, collects
    their outcomes, stops the workers of jobs over time, cancelled or deleted)
    and the heartbeat (the server's liveness, the leases of its jobs, taking
    back other servers' lost jobs). ``on_event(cid, event)`` hears every outcome
    (for the metrics).
    """

    def __init__(self, store: Store, settings: Settings) -> None:
        self.store = store
        self.settings = settings
        self.server_id = ""
        self._ctx = multiprocessing.get_context("spawn")
        self._workers: list[_Worker] = []
        self._lock = threading.Lock()  # guards _workers' claims (read by the heartbeat)
        self._stop = threading.Event()
        self._wake_r, self._wake_w = multiprocessing.Pipe(duplex=False)
        self._woken = threading.Event()
        self._threads: list[threading.Thread] = []
        #: Jobs that ended failed while the database was down: claim -> reason.
        self._unrecorded: dict[Claim, str] = {}
        self.on_event: Callable[[str, str], None] | None = None

    # -- the API side ------------------------------------------------------------
    def start(self) -> None:
        self.server_id = self.store.register_server()
        self._reap()
        for target, name in ((self._dispatch, "jobs"), (self._heartbeat, "heartbeat")):
            thread = threading.Thread(target=target, name=f"undistort-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)

    def wake(self) -> None:
        """Look at the queue and the running jobs now (a job was queued or cancelled)."""
        if self._woken.is_set():  # one byte in the pipe is enough (and bounds the pipe)
            return
        self._woken.set()
        with contextlib.suppress(OSError):  # stopped
            self._wake_w.send_bytes(b"!")

    def pending(self) -> int:
        """Jobs running on this server now."""
        with self._lock:
            return sum(w.claim is not None for w in self._workers)

    def running(self) -> list[Claim]:
        with self._lock:
            return [w.claim for w in self._workers if w.claim is not None]

    def stop(self) -> None:
        """Stop the threads and the workers; the jobs running here go back to the queue."""
        self._stop.set()
        self.wake()
        for thread in self._threads:
            thread.join(30)
        with self._lock:
            workers, self._workers = self._workers, []
        _stop_all(workers)
        if not self.server_id:
            return
        try:
            for cid in self.store.release(self.server_id):
                log.warning("calibration %s: back in the queue (this server stopped)", cid)
                self._emit(cid, "released")
            self.store.unregister_server(self.server_id)
        except Exception as exc:  # the leases run out and another server takes the jobs
            log.warning("could not record shutdown: %s", exc)

    def _emit(self, cid: str, event: str) -> None:
        if self.on_event is not None:
            self.on_event(cid, event)

    # -- the dispatcher thread ----------------------------------------------------
    def _dispatch(self) -> None:
        poll = self.settings.job_poll_seconds
        while not self._stop.is_set():
            for step in (self._collect, self._enforce, self._fill):
                try:
                    step()
                except Exception as exc:  # the database is down: again at the next poll
                    log.warning("jobs: %s failed: %s: %s", step.__name__, type(exc).__name__, exc)
            busy = [w for w in self._workers if w.claim is not None]
            ready = [self._wake_r, *(w.conn for w in busy), *(w.proc.sentinel for w in busy)]
            wait(ready, timeout=poll)  # type: ignore[arg-type]
            while self._wake_r.poll():
                self._wake_r.recv_bytes()
            self._woken.clear()  # a wake from now on sends again; the steps come next anyway

    def _collect(self) -> None:
        """Outcomes of workers that finished their job; workers that died running one."""
        for worker in list(self._workers):
            claim = worker.claim
            if claim is None:
                continue
            try:
                if not worker.conn.poll():
                    if worker.proc.is_alive():
                        continue
                    raise EOFError
                status = str(worker.conn.recv())
            except (EOFError, OSError):
                if _supervisor_gone():
                    # The server was killed and its job workers ended with it:
                    # record nothing (the job is taken over when its lease expires).
                    os._exit(3)
                self._retire(worker)
                code = worker.proc.exitcode
                self._record_failure(claim, f"the worker process died (exit code {code})")
                self._emit(claim.cid, "died")
                continue
            with self._lock:
                worker.claim = None
            self._emit(claim.cid, status)

    def _enforce(self) -> None:
        """Stop the workers of jobs over their time limit or no longer held here."""
        busy = [w for w in self._workers if w.claim is not None]
        if not busy:
            return
        limit = self.settings.job_timeout_seconds
        now = time.monotonic()
        for worker in busy:
            claim = worker.claim
            if claim is not None and now - worker.started > limit:
                self._retire(worker)
                self._record_failure(
                    claim,
                    f"timed out: the job ran over its limit of {limit:g} s "
                    "(UNDISTORT_JOB_TIMEOUT_SECONDS) and was stopped",
                )
                self._emit(claim.cid, "timed_out")
        claims = [w.claim for w in self._workers if w.claim is not None]
        held = self.store.held(claims)
        for worker in list(self._workers):
            claim = worker.claim
            if claim is not None and claim.cid not in held:
                log.info("calibration %s: no longer running here; stopping its worker", claim.cid)
                self._retire(worker)
                self._emit(claim.cid, "stopped")

    def _retire(self, worker: _Worker) -> None:
        with self._lock:
            self._workers.remove(worker)
        worker.kill()

    def _fill(self) -> None:
        """Claim queued jobs while a worker is free."""
        while not self._stop.is_set() and self.pending() < self.settings.job_workers:
            claim = self.store.claim_next(self.server_id, self.settings.job_lease_seconds)
            if claim is None:
                return
            self._hand_over(claim)

    def _hand_over(self, claim: Claim) -> None:
        idle = [w for w in self._workers if w.claim is None]
        for worker in idle:
            if worker.proc.is_alive():
                try:
                    worker.conn.send(claim)
                except OSError:
                    pass
                else:
                    with self._lock:
                        worker.claim, worker.started = claim, time.monotonic()
                    return
            self._retire(worker)
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(
            target=worker_main,
            args=(child, self.store.url, self.settings.max_image_pixels),
            name="undistort-job-worker",
            daemon=True,
        )
        proc.start()
        child.close()
        parent.send(claim)
        with self._lock:
            self._workers.append(_Worker(proc, parent, claim, time.monotonic()))

    def _record_failure(self, claim: Claim, reason: str) -> None:
        """Mark a job failed now, or at the next heartbeat if the database is down."""
        try:
            self.store.fail(claim, reason)
            self._unrecorded.pop(claim, None)
        except SQLAlchemyError:
            log.warning("calibration %s failed; recording it when the database is back", claim.cid)
            self._unrecorded[claim] = reason

    # -- the heartbeat thread -------------------------------------------------------
    def _heartbeat(self) -> None:
        while not self._stop.wait(self.settings.heartbeat_seconds):
            try:
                self.store.heartbeat(self.server_id)
                self.store.renew_leases(self.running(), self.settings.job_lease_seconds)
            except Exception as exc:  # database down: try again next beat
                log.warning("heartbeat failed: %s", exc)
                continue
            self._reap()
            for claim, reason in list(self._unrecorded.items()):
                self._record_failure(claim, reason)

    def _reap(self) -> None:
        """Take back the jobs of servers that are gone (any server's, this one's too)."""
        try:
            reaped = self.store.reap(
                self.settings.job_lease_seconds, self.settings.job_max_attempts
            )
        except Exception as exc:
            log.warning("could not look for lost jobs: %s", exc)
            return
        for cid in reaped.requeued:
            log.warning("calibration %s: its server is gone; back in the queue", cid)
            self._emit(cid, "requeued")
        for cid in reaped.failed:
            log.warning("calibration %s: its server is gone, no attempts left; failed", cid)
            self._emit(cid, FAILED)
        if reaped.requeued:
            self.wake()
