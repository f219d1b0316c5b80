"""Jobs: queued with their inputs, read back, listed, cancelled and retried.

Jobs queue in the ``calibrations`` table: calibrations, and verifications too
large to answer at once (``kind`` says which; one queue, one set of bounds).
Inputs are stored once by content (sha256) and shared by the jobs that use them.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from typing import cast

from sqlalchemy import func, null, select, text
from sqlalchemy.orm import Session

from service.db import (
    BlobRow,
    CalibrationInputRow,
    CalibrationRow,
    DetectionRow,
    utcnow,
)
from service.errors import ConflictError, NotFoundError, QueueFullError, TooManyJobsError
from service.options import JobOptions, options_of
from service.records import (
    CALIBRATION,
    CANCELLED,
    CANCELLED_REASON,
    IMAGES,
    LIVE_STATES,
    QUEUED,
    RETRYABLE_STATES,
    InputKind,
    Job,
    JobKind,
    JobStatus,
    QueueLimits,
    StoredInput,
    Upload,
)
from service.store.base import StoreBase, aware, camera_row, sha256_hex
from service.store.queue import to_queue

#: Key of the PostgreSQL advisory lock that makes the queue bound exact across replicas.
_QUEUE_LOCK_KEY = 0x756E6471  # "undq"


def _check_camera_jobs(s: Session, camera_id: str, limits: QueueLimits) -> None:
    """Refuse one more live job of a camera (whose row the caller has locked)."""
    live = s.scalar(
        select(func.count()).where(
            CalibrationRow.camera_id == camera_id, CalibrationRow.status.in_(LIVE_STATES)
        )
    )
    if int(live or 0) >= limits.max_per_camera:
        raise TooManyJobsError(
            f"camera {camera_id!r} has {live} jobs (calibrations, verifications) queued "
            "or running, the limit "
            f"(UNDISTORT_MAX_JOBS_PER_CAMERA) is {limits.max_per_camera}; wait for one "
            "to finish or cancel one",
            retry_after=limits.retry_after,
        )


class Jobs(StoreBase):
    """The jobs of the queue as records: queued, read, listed, cancelled, retried."""

    def create_job(
        self,
        camera_id: str,
        options: JobOptions,
        input_kind: InputKind,
        uploads: Sequence[Upload] = (),
        inputs_from: str | None = None,
        limits: QueueLimits | None = None,
    ) -> Job:
        """Queue a job (its kind is its options': a calibration or a verification) with
        its inputs stored (by sha256) in the same transaction.

        ``inputs_from`` reuses the inputs of an earlier calibration of the same
        camera instead of ``uploads`` (refitting another model needs no upload).

        Raises:
            TooManyJobsError: the camera has ``limits.max_per_camera`` live jobs.
            QueueFullError: ``limits.max_queued`` jobs are queued already.
        """
        now = utcnow()
        cid = uuid.uuid4().hex
        kind = options.kind

        def work(s: Session) -> None:
            camera_row(s, camera_id, lock=True)
            if limits is not None:
                _check_camera_jobs(s, camera_id, limits)
            stored_kind = input_kind
            if inputs_from is not None:
                source = s.get(CalibrationRow, inputs_from)
                if source is None or source.camera_id != camera_id or source.kind != CALIBRATION:
                    raise NotFoundError(
                        f"calibration {inputs_from!r} of camera {camera_id!r} not found"
                    )
                stored_kind = cast(InputKind, source.input_kind)
                rows = s.execute(
                    select(CalibrationInputRow.name, CalibrationInputRow.sha256)
                    .where(CalibrationInputRow.calibration_id == inputs_from)
                    .order_by(CalibrationInputRow.position)
                ).all()
                items = [(name, sha) for name, sha in rows]
            else:
                items = []
                for up in uploads:
                    sha = sha256_hex(up.data)
                    if s.get(BlobRow, sha) is None:
                        s.add(BlobRow(sha256=sha, size=len(up.data), data=up.data))
                        s.flush()
                    items.append((up.name, sha))
            row = CalibrationRow(
                id=cid,
                kind=kind,
                camera_id=camera_id,
                status=QUEUED,
                options=options.to_dict(),
                input_kind=stored_kind,
                stage="queued",
                progress_done=0,
                progress_total=len(items) if stored_kind == IMAGES else 0,
                fraction=0.0,
                attempts=0,
                attempts_at_retry=0,
                server_id=None,
                created_at=now,
                updated_at=now,
                queued_at=now,
            )
            if limits is not None:  # last, so the queue's lock is held only to the commit
                self._check_queue(s, limits)
            s.add(row)
            s.flush()
            for i, (name, sha) in enumerate(items):
                s.add(CalibrationInputRow(calibration_id=cid, position=i, name=name, sha256=sha))

        self._transact(work)
        return self.get_job(cid, kind=kind)

    def _check_queue(self, s: Session, limits: QueueLimits) -> None:
        """Refuse one more queued job past the bound of the whole queue."""
        if self.is_postgres:  # one count-and-insert at a time across replicas
            s.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": _QUEUE_LOCK_KEY})
        queued = s.scalar(select(func.count()).where(CalibrationRow.status == QUEUED))
        if int(queued or 0) >= limits.max_queued:
            raise QueueFullError(
                f"the job queue is full ({queued} jobs queued, the limit "
                f"UNDISTORT_MAX_QUEUED_JOBS is {limits.max_queued}); retry later",
                retry_after=limits.retry_after,
            )

    def get_job(self, cid: str, with_data: bool = False, kind: JobKind | None = CALIBRATION) -> Job:
        """The job ``cid`` of ``kind`` (None: of any kind); NotFoundError if there is none."""
        with self._read() as s:
            row = s.get(CalibrationRow, cid)
            if row is None or (kind is not None and row.kind != kind):
                raise NotFoundError(f"{kind or 'job'} {cid!r} not found")
            data_col = BlobRow.data if with_data else null().label("data")
            found = s.execute(
                select(
                    CalibrationInputRow.position,
                    CalibrationInputRow.name,
                    CalibrationInputRow.sha256,
                    BlobRow.size,
                    data_col,
                )
                .join(BlobRow, BlobRow.sha256 == CalibrationInputRow.sha256)
                .where(CalibrationInputRow.calibration_id == cid)
                .order_by(CalibrationInputRow.position)
            ).all()
            inputs = [StoredInput(p, n, h, z, d) for p, n, h, z, d in found]
            key = (
                options_of(row.kind, row.options).detection_key
                if row.input_kind == IMAGES
                else None
            )
            det_rows = (
                s.execute(
                    select(DetectionRow.sha256, DetectionRow.result).where(
                        DetectionRow.target == key,
                        DetectionRow.sha256.in_([i.sha256 for i in inputs]),
                    )
                ).all()
                if key is not None
                else []
            )
            return Job(
                row.id,
                row.camera_id,
                cast(JobStatus, row.status),
                dict(row.options),
                cast(InputKind, row.input_kind),
                row.stage,
                row.progress_done,
                row.progress_total,
                row.fraction,
                row.result,
                row.error,
                row.profile_version,
                row.attempts,
                aware(row.created_at),
                aware(row.updated_at),
                aware(row.queued_at),
                None if row.started_at is None else aware(row.started_at),
                row.server_id,
                inputs,
                {sha: res for sha, res in det_rows},
                cast(JobKind, row.kind),
            )

    def list_calibrations(
        self, camera_id: str, limit: int | None = None, offset: int = 0, newest_first: bool = False
    ) -> list[Job]:
        """The camera's calibrations, oldest (or newest) first (``limit`` of them from
        ``offset``)."""
        order = (CalibrationRow.created_at, CalibrationRow.id)
        with self._read() as s:
            camera_row(s, camera_id)
            ids = s.scalars(
                select(CalibrationRow.id)
                .where(CalibrationRow.camera_id == camera_id, CalibrationRow.kind == CALIBRATION)
                .order_by(*(c.desc() for c in order) if newest_first else order)
                .limit(limit)
                .offset(offset)
            ).all()
        return [self.get_job(cid) for cid in ids]

    def load_inputs(self, cid: str) -> list[StoredInput]:
        """The stored inputs with their bytes, each checked against its sha256."""
        inputs = self.get_job(cid, with_data=True, kind=None).inputs
        for item in inputs:
            if item.data is None or sha256_hex(item.data) != item.sha256:
                raise RuntimeError(f"stored input {item.name!r} of job {cid} is corrupt")
        return inputs

    def cancel(self, cid: str, kind: JobKind = CALIBRATION) -> Job:
        """Cancel a queued or running job (its server stops the worker when it next looks).

        Raises:
            NotFoundError: no such job of ``kind``.
            ConflictError: the job has ended already.
        """
        with self._write() as s:
            row = s.get(CalibrationRow, cid, with_for_update=True)
            if row is None or row.kind != kind:
                raise NotFoundError(f"{kind} {cid!r} not found")
            if row.status not in LIVE_STATES:
                raise ConflictError(
                    f"{kind} {cid} is {row.status}; only a queued or running one can be cancelled"
                )
            row.status = CANCELLED
            row.stage = CANCELLED
            row.error = CANCELLED_REASON
            row.lease_expires_at = None
            row.updated_at = utcnow()
        return self.get_job(cid, kind=kind)

    def requeue(
        self, cid: str, limits: QueueLimits | None = None, kind: JobKind = CALIBRATION
    ) -> Job:
        """Put a failed or cancelled job back in the queue (its inputs are already stored)."""

        def work(s: Session) -> None:
            camera_id = s.scalar(
                select(CalibrationRow.camera_id).where(
                    CalibrationRow.id == cid, CalibrationRow.kind == kind
                )
            )
            if camera_id is None:
                raise NotFoundError(f"{kind} {cid!r} not found")
            camera_row(s, camera_id, lock=True)  # the camera first, as everywhere
            row = s.get(CalibrationRow, cid, with_for_update=True)
            if row is None:  # deleted with its camera meanwhile
                raise NotFoundError(f"{kind} {cid!r} not found")
            if row.status not in RETRYABLE_STATES:
                raise ConflictError(
                    f"{kind} {cid} is {row.status}; only a failed or cancelled one can be retried"
                )
            if limits is not None:
                _check_camera_jobs(s, camera_id, limits)
                self._check_queue(s, limits)
            to_queue(row, "queued", utcnow())
            row.attempts_at_retry = row.attempts  # a fresh budget of automatic restarts
            row.error = None
            row.result = None

        self._transact(work)
        return self.get_job(cid, kind=kind)
