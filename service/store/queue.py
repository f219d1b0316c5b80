"""The queue: claims under leases, progress and ends of running jobs, and the servers.

A server with a free worker claims the oldest queued job (``SELECT ... FOR UPDATE
SKIP LOCKED`` on PostgreSQL, so replicas never claim the same job and never wait
for each other; on SQLite the write lock that ``BEGIN IMMEDIATE`` takes
serialises the claims), and holds it under a lease its heartbeat renews. A job
whose lease ran out (its server died) goes back to the queue for any server to
take over, up to a bound on its attempts. Every write of a running job names its
:class:`~service.records.Claim`, so the worker of a claim that was lost
(cancelled, taken over) can no longer change it.
"""

from __future__ import annotations

import datetime as dt
import os
import uuid
from collections.abc import Sequence
from typing import Any, cast

from sqlalchemy import CursorResult, delete, func, select, update
from sqlalchemy.orm import Session

from service.db import CalibrationRow, ServerRow, utcnow
from service.records import (
    FAILED,
    QUEUED,
    REJECTED,
    RELEASED_STAGE,
    RUNNING,
    SUCCEEDED,
    TAKEN_OVER_STAGE,
    Claim,
    JobKind,
    JobStatus,
    Reaped,
)
from service.store.base import StoreBase, aware, camera_row
from service.store.profiles import insert_version


def held_by(claim: Claim) -> Any:
    """The SQL condition that ``claim`` still holds its job."""
    return (
        (CalibrationRow.id == claim.cid)
        & (CalibrationRow.status == RUNNING)
        & (CalibrationRow.server_id == claim.server_id)
        & (CalibrationRow.attempts == claim.attempt)
    )


def lock_held(s: Session, claim: Claim) -> CalibrationRow | None:
    """Lock the job's camera and the job's row, if ``claim`` still holds the job (else
    None: its camera deleted, the job cancelled or taken over meanwhile)."""
    camera_id = s.scalar(select(CalibrationRow.camera_id).where(CalibrationRow.id == claim.cid))
    if camera_id is None:
        return None
    # the camera's row first, then the job's: the order delete_camera locks them in
    camera_row(s, camera_id, lock=True)
    row = s.get(CalibrationRow, claim.cid, with_for_update=True)
    if row is None or (row.status, row.server_id, row.attempts) != (
        RUNNING,
        claim.server_id,
        claim.attempt,
    ):
        return None
    return row


def to_queue(row: CalibrationRow, stage: str, now: dt.datetime) -> None:
    """Put the job of ``row`` (back) in the queue, with ``stage`` saying why."""
    row.status = QUEUED
    row.stage = stage
    row.server_id = None
    row.progress_done = 0
    row.fraction = 0.0
    row.started_at = None
    row.lease_expires_at = None
    row.queued_at = now
    row.updated_at = now


class Queue(StoreBase):
    """Claims, leases, progress and the end of running jobs; the servers that run them."""

    def claim_next(self, server_id: str, lease_seconds: float) -> Claim | None:
        """Take the oldest queued job for ``server_id`` under a lease; None if none is queued.

        ``FOR UPDATE SKIP LOCKED`` lets replicas claim at once without taking the
        same job or waiting on each other's; SQLite ignores it and serialises the
        claims on its write lock instead.
        """
        with self._read() as s:  # a look first: an empty queue takes no write lock
            first = select(CalibrationRow.id).where(CalibrationRow.status == QUEUED).limit(1)
            if s.scalar(first) is None:
                return None
        now = utcnow()
        with self._write() as s:
            row = s.scalars(
                select(CalibrationRow)
                .where(CalibrationRow.status == QUEUED)
                .order_by(CalibrationRow.queued_at, CalibrationRow.id)
                .limit(1)
                .with_for_update(skip_locked=True)
            ).one_or_none()
            if row is None:
                return None
            row.status = RUNNING
            row.server_id = server_id
            row.stage = "starting"
            row.attempts += 1
            row.started_at = now
            row.lease_expires_at = now + dt.timedelta(seconds=lease_seconds)
            row.updated_at = now
            return Claim(row.id, server_id, row.attempts, cast(JobKind, row.kind))

    def queued(self) -> int:
        """Jobs waiting in the queue (of every server)."""
        with self._read() as s:
            n = s.scalar(select(func.count()).where(CalibrationRow.status == QUEUED))
        return int(n or 0)

    def held(self, claims: Sequence[Claim]) -> set[str]:
        """The ids of those ``claims`` that still hold their job (not cancelled, deleted,
        finished or taken over)."""
        if not claims:
            return set()
        with self._read() as s:
            rows = s.execute(
                select(CalibrationRow.id, CalibrationRow.server_id, CalibrationRow.attempts).where(
                    CalibrationRow.id.in_([c.cid for c in claims]),
                    CalibrationRow.status == RUNNING,
                )
            ).all()
        now = {(cid, sid, n) for cid, sid, n in rows}
        return {c.cid for c in claims if (c.cid, c.server_id, c.attempt) in now}

    def renew_leases(self, claims: Sequence[Claim], lease_seconds: float) -> None:
        """Extend the leases of the jobs ``claims`` still hold (the heartbeat does this)."""
        if not claims:
            return
        now = utcnow()
        with self._write() as s:
            for claim in claims:
                s.execute(
                    update(CalibrationRow)
                    .where(held_by(claim))
                    .values(lease_expires_at=now + dt.timedelta(seconds=lease_seconds))
                )

    def set_progress(
        self,
        claim: Claim,
        stage: str,
        done: int | None = None,
        total: int | None = None,
        fraction: float | None = None,
    ) -> None:
        values: dict[str, Any] = {"stage": stage, "updated_at": utcnow()}
        if done is not None:
            values["progress_done"] = done
        if total is not None:
            values["progress_total"] = total
        if fraction is not None:
            values["fraction"] = fraction
        with self._write() as s:
            s.execute(update(CalibrationRow).where(held_by(claim)).values(**values))

    def succeed(
        self, claim: Claim, result: dict[str, Any], document: str, rejected: str | None = None
    ) -> int | None:
        """Store the result and the new profile version in one transaction.

        With ``rejected`` (the quality gate's reasons) the job ends
        :data:`REJECTED` and its version is stored but not activated.

        Returns the new version, or None when ``claim`` no longer holds the job
        (its camera deleted, the job cancelled or taken over meanwhile).
        """

        def work(s: Session) -> int | None:
            row = lock_held(s, claim)
            if row is None:
                return None
            version = insert_version(
                s, row.camera_id, document, "calibration", claim.cid, activate=rejected is None
            )
            row.status = SUCCEEDED if rejected is None else REJECTED
            row.stage = "done" if rejected is None else REJECTED
            row.fraction = 1.0
            row.result = result
            row.error = rejected
            row.profile_version = version.version
            row.lease_expires_at = None
            row.updated_at = utcnow()
            return version.version

        return self._transact(work)

    def fail(self, claim: Claim, reason: str, result: dict[str, Any] | None = None) -> bool:
        """End the job of ``claim`` failed with ``reason``; False if the claim was lost."""
        return self._end(claim, FAILED, reason, result)

    def _end(
        self, claim: Claim, status: JobStatus, reason: str, result: dict[str, Any] | None = None
    ) -> bool:
        with self._write() as s:
            done = s.execute(
                update(CalibrationRow)
                .where(held_by(claim))
                .values(
                    status=status,
                    stage=status,
                    error=reason,
                    result=result,
                    lease_expires_at=None,
                    updated_at=utcnow(),
                )
            )
        return bool(cast(CursorResult[Any], done).rowcount)

    def release(self, server_id: str) -> list[str]:
        """Put every job running on ``server_id`` back in the queue (a server stopping).

        One statement whatever happened to the jobs meanwhile (a deleted camera's
        job is simply no longer there); returns the ids requeued.
        """
        now = utcnow()
        with self._write() as s:
            rows = s.scalars(
                select(CalibrationRow)
                .where(CalibrationRow.server_id == server_id, CalibrationRow.status == RUNNING)
                .with_for_update()
            ).all()
            for row in rows:
                to_queue(row, RELEASED_STAGE, now)
            return [row.id for row in rows]

    # -- servers and interrupted jobs ---------------------------------------------
    def register_server(self) -> str:
        """A new server id, alive from now on."""
        sid = uuid.uuid4().hex
        self.heartbeat(sid)
        return sid

    def heartbeat(self, server_id: str) -> None:
        """Say ``server_id`` is alive; registers it again if another server gave it up for
        gone (its heartbeat was late, e.g. while the database was down)."""
        now = utcnow()
        with self._write() as s:
            row = s.get(ServerRow, server_id)
            if row is None:
                s.add(
                    ServerRow(
                        id=server_id,
                        hostname=self.host,
                        pid=os.getpid(),
                        started_at=now,
                        heartbeat_at=now,
                    )
                )
            else:
                row.heartbeat_at = now

    def unregister_server(self, server_id: str) -> None:
        with self._write() as s:
            s.execute(delete(ServerRow).where(ServerRow.id == server_id))

    def reap(self, lease_seconds: float, max_attempts: int) -> Reaped:
        """Take back the jobs whose server is gone: to the queue, or failed after the last try.

        A job is lost when its lease has run out, or its server is gone: a server
        whose heartbeat is older than ``lease_seconds``, or that ran on this host
        (registered under :attr:`host`) and whose process no longer exists (so a
        restarted server takes over its own cut-off jobs at once). Gone servers'
        rows are removed.
        """
        now = utcnow()
        host = self.host
        out = Reaped()
        with self._write() as s:
            alive = set()
            for server in s.scalars(select(ServerRow).order_by(ServerRow.id)).all():
                fresh = (now - aware(server.heartbeat_at)).total_seconds() <= lease_seconds
                if fresh and not (server.hostname == host and not _pid_alive(server.pid)):
                    alive.add(server.id)
                else:
                    s.delete(server)
            running = s.scalars(
                select(CalibrationRow)
                .where(CalibrationRow.status == RUNNING)
                .with_for_update(skip_locked=True)
            ).all()
            for job in running:
                expired = job.lease_expires_at is None or aware(job.lease_expires_at) < now
                if job.server_id in alive and not expired:
                    continue
                tries = job.attempts - job.attempts_at_retry
                if tries >= max_attempts:
                    since = " since its last retry" if job.attempts_at_retry else ""
                    job.status = FAILED
                    job.stage = FAILED
                    job.error = (
                        f"gave up after {tries} attempts{since} (UNDISTORT_JOB_MAX_ATTEMPTS="
                        f"{max_attempts}): the server running it stopped before it finished "
                        "and its lease expired"
                    )
                    job.lease_expires_at = None
                    job.updated_at = now
                    out.failed.append(job.id)
                else:
                    to_queue(job, TAKEN_OVER_STAGE, now)
                    out.requeued.append(job.id)
        return out


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
