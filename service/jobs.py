"""Jobs: queued in the database, run by worker processes of any server.

Two kinds share the one queue: calibrations (a new profile version) and
verifications too large to answer at once (a stored drift check); the claim
names the kind, and :data:`service.worker.RUNNERS` the function its worker runs.

A route submits, retries or cancels a job through the server's :class:`JobRunner`
(the store's write, the wake-up of the dispatcher and the event the metrics
count, in one place). The runner keeps up to ``job_workers`` worker processes
busy: it claims the oldest queued job in the database under a lease
(:meth:`Store.claim_next`), hands it to an idle worker (:mod:`service.worker`),
and watches the worker.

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
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess

from sqlalchemy.exc import SQLAlchemyError

from service.options import JobOptions
from service.records import (
    CALIBRATION,
    FAILED,
    Claim,
    InputKind,
    Job,
    JobKind,
    QueueLimits,
    Upload,
)
from service.settings import Settings
from service.store import Store
from service.worker import supervisor_gone, worker_main

log = logging.getLogger(__name__)

#: Seconds a stopped worker gets to exit after SIGTERM before it is killed.
STOP_GRACE = 5.0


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
        #: Requests doing a job's kind of work themselves now (:meth:`inline_slot`).
        self._inline = 0

    # -- the API side ------------------------------------------------------------
    def limits(self) -> QueueLimits:
        """The bounds a job is held to when it joins the queue."""
        s = self.settings
        return QueueLimits(s.max_queued_jobs, s.max_jobs_per_camera, s.job_retry_after_seconds)

    def submit(
        self,
        camera_id: str,
        options: JobOptions,
        input_kind: InputKind,
        uploads: Sequence[Upload] = (),
        inputs_from: str | None = None,
    ) -> Job:
        """Queue a job (:meth:`Store.create_job`, held to :meth:`limits`) and look at
        the queue now."""
        job = self.store.create_job(
            camera_id, options, input_kind, uploads, inputs_from, limits=self.limits()
        )
        self._queued(job.id, "queued")
        return job

    def retry(self, cid: str, kind: JobKind = CALIBRATION) -> Job:
        """Queue a failed or cancelled job again, from its stored inputs."""
        job = self.store.requeue(cid, self.limits(), kind=kind)
        self._queued(cid, "retried")
        return job

    def cancel(self, cid: str, kind: JobKind = CALIBRATION) -> Job:
        """Cancel a queued or running job; its worker (on whichever server) stops within
        ``job_poll_seconds``."""
        job = self.store.cancel(cid, kind=kind)
        self._queued(cid, "cancelled")
        return job

    def delete_camera(self, camera_id: str) -> None:
        """Delete a camera (:meth:`Store.delete_camera`); its running jobs' workers, on
        whichever server, stop at their next look."""
        self.store.delete_camera(camera_id)
        self.wake()

    def _queued(self, cid: str, event: str) -> None:
        self.wake()
        self._emit(cid, event)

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

    @contextlib.contextmanager
    def inline_slot(self) -> Iterator[bool]:
        """One of this server's ``job_workers`` slots for work a request does itself
        (a small verification answered at once): yields whether one was free. The slots
        are shared with the running jobs, so a request that finds none queues its work
        as a job (under the queue's 429/503 bounds) instead of adding to the CPU load."""
        with self._lock:
            busy = sum(w.claim is not None for w in self._workers) + self._inline
            free = busy < self.settings.job_workers
            if free:
                self._inline += 1
        try:
            yield free
        finally:
            if free:
                with self._lock:
                    self._inline -= 1
                self.wake()  # a queued job may take the slot now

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
                if supervisor_gone():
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
        while not self._stop.is_set() and self.pending() + self._inline < self.settings.job_workers:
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
            args=(child, self.store.url, self.settings.max_image_pixels, os.getpid()),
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
