"""Persistence: cameras, profile versions, calibration jobs and their inputs.

Every public method is one transaction: either all of its writes are visible
or none is, so no half-written profile version can ever be read. Profile
versions are numbered per camera without gaps or duplicates even when two
calibrations finish at once: the camera row is locked (``SELECT ... FOR
UPDATE`` on PostgreSQL, ``BEGIN IMMEDIATE`` on SQLite) before the next number
is taken, and the (camera, version) primary key is the backstop, with a retry.

Jobs queue in the ``calibrations`` table: calibrations, and verifications too
large to answer at once (``kind`` says which; one queue, one set of bounds). A
server with a free worker claims the oldest queued one (``SELECT ... FOR UPDATE
SKIP LOCKED`` on PostgreSQL, so replicas never claim the same job and never wait
for each other; on SQLite the write lock that ``BEGIN IMMEDIATE`` takes
serialises the claims), and holds it under a lease its heartbeat renews. A job whose lease ran out (its
server died) goes back to the queue for any server to take over, up to a bound
on its attempts. Every write of a running job names its :class:`Claim`, so the
worker of a claim that was lost (cancelled, taken over) can no longer change it.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import os
import socket
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, TypeVar, cast

from sqlalchemy import (
    CursorResult,
    Engine,
    Row,
    bindparam,
    delete,
    func,
    null,
    select,
    text,
    update,
)
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from calib.detect import target_from_dict
from calib.errors import InvalidInputError
from service.db import (
    BEGIN_IMMEDIATE,
    SINGLE_READ,
    BlobRow,
    CalibrationInputRow,
    CalibrationRow,
    CameraRow,
    DetectionRow,
    ProfileVersionRow,
    ServerRow,
    VerificationRow,
    make_engine,
    utcnow,
)
from service.errors import ConflictError, NotFoundError, QueueFullError, TooManyJobsError

T = TypeVar("T")

#: Job states; ``queued`` and ``running`` are the live ones, the others are final.
QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELLED = (
    "queued",
    "running",
    "succeeded",
    "failed",
    "cancelled",
)
#: A job whose fit the quality gate failed: it ended, its profile version is stored
#: for inspection but not activated (activation needs ``force``).
REJECTED = "rejected"
LIVE_STATES = (QUEUED, RUNNING)
#: States a job can be retried from (``POST /calibrations/{cid}/retry``).
RETRYABLE_STATES = (FAILED, CANCELLED)
#: The stage of a job put back in the queue because its server stopped or died.
RELEASED_STAGE = "requeued: server stopped"
TAKEN_OVER_STAGE = "requeued: lease expired"
CANCELLED_REASON = "cancelled by request"
#: Job kinds: a calibration makes a profile version; a verification stores a drift check.
CALIBRATION, VERIFICATION = "calibration", "verification"
#: Key of the PostgreSQL advisory lock that makes the queue bound exact across replicas.
_QUEUE_LOCK_KEY = 0x756E6471  # "undq"


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def detection_key(options: dict[str, Any]) -> str | None:
    """The key of an image calibration's stored detections: its target's description
    (None when the options describe no valid target)."""
    try:
        return target_from_dict(options).description
    except InvalidInputError:
        return None


@dataclass(frozen=True)
class Camera:
    id: str
    description: str
    created_at: dt.datetime
    active_version: int | None
    versions: int = 0


@dataclass(frozen=True)
class ProfileVersion:
    camera_id: str
    version: int
    document: str
    sha256: str
    source: str
    calibration_id: str | None
    created_at: dt.datetime
    active: bool
    #: the version that was active when this one was added
    previous_version: int | None = None


@dataclass(frozen=True)
class Verification:
    """One stored drift check (``result`` is :meth:`calib.verify.Verification.to_dict`)."""

    id: str
    camera_id: str
    profile_version: int
    verdict: str
    rms: float
    max_rms_px: float
    input_kind: str
    result: dict[str, Any]
    created_at: dt.datetime


@dataclass(frozen=True)
class Upload:
    """One uploaded calibration input before it is stored."""

    name: str
    data: bytes


@dataclass(frozen=True)
class StoredInput:
    position: int
    name: str
    sha256: str
    size: int
    data: bytes | None = None


@dataclass(frozen=True)
class Claim:
    """One attempt of a job on one server: what its writes must still match."""

    cid: str
    server_id: str
    attempt: int
    #: what the job is (:data:`CALIBRATION`, :data:`VERIFICATION`): what its worker runs
    kind: str = CALIBRATION


@dataclass(frozen=True)
class QueueLimits:
    """Bounds checked when a job joins the queue (settings ``max_queued_jobs`` ...)."""

    max_queued: int
    max_per_camera: int
    retry_after: int


@dataclass(frozen=True)
class Reaped:
    """Jobs whose lease ran out: back in the queue, or failed after their last attempt."""

    requeued: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Calibration:
    """A job of the queue: a calibration, or (``kind`` :data:`VERIFICATION`) a queued
    drift check, whose ``options`` name its target, threshold and profile version."""

    id: str
    camera_id: str
    status: str
    options: dict[str, Any]
    input_kind: str
    stage: str
    progress_done: int
    progress_total: int
    fraction: float
    result: dict[str, Any] | None
    error: str | None
    profile_version: int | None
    attempts: int
    created_at: dt.datetime
    updated_at: dt.datetime
    queued_at: dt.datetime | None = None
    started_at: dt.datetime | None = None
    server_id: str | None = None
    inputs: list[StoredInput] = field(default_factory=list)
    detections: dict[str, dict[str, Any]] = field(default_factory=dict)
    kind: str = CALIBRATION


def _aware(t: dt.datetime) -> dt.datetime:
    """SQLite drops the time zone; every stored time is UTC."""
    return t if t.tzinfo else t.replace(tzinfo=dt.UTC)


def _camera(row: CameraRow, versions: int = 0) -> Camera:
    return Camera(row.id, row.description, _aware(row.created_at), row.active_version, versions)


#: The columns of a profile version, in the order get_profile selects them.
_VERSION_NAMES = (
    "camera_id", "version", "document", "sha256", "source", "calibration_id", "created_at",
    "previous_version",
)  # fmt: skip
_VERSION_COLUMNS = tuple(getattr(ProfileVersionRow, name) for name in _VERSION_NAMES)


def _profile_query(version: Any) -> Any:
    """A camera's active version number, joined with its profile version ``version``."""
    pv = ProfileVersionRow
    return (
        select(CameraRow.active_version, *_VERSION_COLUMNS)
        .select_from(CameraRow)
        .outerjoin(pv, (pv.camera_id == CameraRow.id) & (pv.version == version))
        .where(CameraRow.id == bindparam("camera_id"))
    )


_ACTIVE_PROFILE = _profile_query(CameraRow.active_version)
_PROFILE_VERSION = _profile_query(bindparam("version"))


def _version(row: ProfileVersionRow | Row[Any], active: int | None) -> ProfileVersion:
    """The public record of a version from its ORM row or a row of its columns."""
    return ProfileVersion(
        row.camera_id,
        row.version,
        row.document,
        row.sha256,
        row.source,
        row.calibration_id,
        _aware(row.created_at),
        row.version == active,
        row.previous_version,
    )


def _verification_row(
    vid: str, camera_id: str, profile_version: int, input_kind: str, result: dict[str, Any]
) -> VerificationRow:
    return VerificationRow(
        id=vid,
        camera_id=camera_id,
        profile_version=profile_version,
        verdict=str(result["verdict"]),
        rms=float(result["rms"]),
        max_rms_px=float(result["max_rms_px"]),
        input_kind=input_kind,
        result=result,
        created_at=utcnow(),
    )


def _verification(row: VerificationRow) -> Verification:
    return Verification(
        row.id,
        row.camera_id,
        row.profile_version,
        row.verdict,
        row.rms,
        row.max_rms_px,
        row.input_kind,
        row.result,
        _aware(row.created_at),
    )


class Store:
    """The one way the service reads and writes its database."""

    def __init__(self, url: str, engine: Engine | None = None, host: str = "") -> None:
        self.url = url
        #: The name this process's servers register under (default: the host name).
        self.host = host or socket.gethostname()
        self.engine = engine or make_engine(url)
        self._write_engine = self.engine.execution_options(**{BEGIN_IMMEDIATE: True})
        self.is_postgres = self.engine.dialect.name == "postgresql"
        #: For one read statement, which is its own consistent snapshot: no transaction
        #: around it (on PostgreSQL that is two round trips of three, BEGIN and ROLLBACK).
        self.single_read_engine = self.engine.execution_options(
            **({"isolation_level": "AUTOCOMMIT"} if self.is_postgres else {SINGLE_READ: True})
        )

    def close(self) -> None:
        self.engine.dispose()

    @contextmanager
    def _read(self) -> Iterator[Session]:
        with Session(self.engine, expire_on_commit=False) as s, s.begin():
            yield s

    @contextmanager
    def _write(self) -> Iterator[Session]:
        with Session(self._write_engine, expire_on_commit=False) as s, s.begin():
            yield s

    def _transact(self, work: Callable[[Session], T], retries: int = 5) -> T:
        """Run ``work`` in one write transaction; from the start again when it lost a race
        on a unique key (a version number, an uploaded blob) to a concurrent writer."""
        for attempt in range(retries):
            try:
                with self._write() as s:
                    return work(s)
            except IntegrityError:
                if attempt == retries - 1:
                    raise
        raise AssertionError("unreachable")

    def ping(self) -> None:
        with self.engine.connect() as conn:
            conn.execute(text("SELECT 1"))

    # -- cameras --------------------------------------------------------------
    def create_camera(self, camera_id: str, description: str = "") -> Camera:
        try:
            with self._write() as s:
                if s.get(CameraRow, camera_id) is not None:
                    raise ConflictError(f"camera {camera_id!r} already exists")
                row = CameraRow(id=camera_id, description=description, created_at=utcnow())
                s.add(row)
        except IntegrityError:
            raise ConflictError(f"camera {camera_id!r} already exists") from None
        return _camera(row)

    def list_cameras(self, limit: int | None = None, offset: int = 0) -> list[Camera]:
        with self._read() as s:
            grouped = s.execute(
                select(ProfileVersionRow.camera_id, func.count()).group_by(
                    ProfileVersionRow.camera_id
                )
            ).all()
            counts: dict[str, int] = {camera_id: int(n) for camera_id, n in grouped}
            rows = s.scalars(
                select(CameraRow).order_by(CameraRow.id).limit(limit).offset(offset)
            ).all()
            return [_camera(r, counts.get(r.id, 0)) for r in rows]

    def get_camera(self, camera_id: str) -> Camera:
        with self._read() as s:
            row = self._camera_row(s, camera_id)
            n = s.scalar(select(func.count()).where(ProfileVersionRow.camera_id == camera_id))
            return _camera(row, int(n or 0))

    @staticmethod
    def _camera_row(s: Session, camera_id: str, lock: bool = False) -> CameraRow:
        query = select(CameraRow).where(CameraRow.id == camera_id)
        if lock:
            query = query.with_for_update()
        row = s.scalars(query).one_or_none()
        if row is None:
            raise NotFoundError(f"camera {camera_id!r} not found")
        return row

    def delete_camera(self, camera_id: str) -> None:
        """Delete a camera with its versions, calibrations and now unused uploads."""
        with self._write() as s:
            row = self._camera_row(s, camera_id, lock=True)
            cids = select(CalibrationRow.id).where(CalibrationRow.camera_id == camera_id)
            s.execute(
                delete(CalibrationInputRow).where(CalibrationInputRow.calibration_id.in_(cids))
            )
            s.execute(delete(CalibrationRow).where(CalibrationRow.camera_id == camera_id))
            s.execute(delete(ProfileVersionRow).where(ProfileVersionRow.camera_id == camera_id))
            s.execute(delete(VerificationRow).where(VerificationRow.camera_id == camera_id))
            s.delete(row)
            s.flush()
            used = select(CalibrationInputRow.sha256)
            s.execute(delete(DetectionRow).where(DetectionRow.sha256.not_in(used)))
            s.execute(delete(BlobRow).where(BlobRow.sha256.not_in(used)))

    # -- profile versions -------------------------------------------------------
    def add_profile_version(
        self, camera_id: str, document: str, source: str, calibration_id: str | None = None
    ) -> ProfileVersion:
        """Store ``document`` as the camera's next version and make it active."""
        row = self._transact(
            lambda s: self._insert_version(s, camera_id, document, source, calibration_id)
        )
        return _version(row, row.version)

    def _insert_version(
        self,
        s: Session,
        camera_id: str,
        document: str,
        source: str,
        calibration_id: str | None,
        activate: bool = True,
    ) -> ProfileVersionRow:
        camera = self._camera_row(s, camera_id, lock=True)
        last = s.scalar(
            select(func.max(ProfileVersionRow.version)).where(
                ProfileVersionRow.camera_id == camera_id
            )
        )
        row = ProfileVersionRow(
            camera_id=camera_id,
            version=int(last or 0) + 1,
            document=document,
            sha256=sha256_hex(document.encode()),
            source=source,
            calibration_id=calibration_id,
            created_at=utcnow(),
            previous_version=camera.active_version,
        )
        s.add(row)
        if activate:
            camera.active_version = row.version
        s.flush()
        return row

    def get_profile(self, camera_id: str, version: int | None = None) -> ProfileVersion:
        """The active version (or ``version``) of a camera's profile.

        One prepared statement (the camera joined with the version), outside a
        transaction, its row read as it is: every request that serves a profile
        (maps, images, points) starts here. An ORM session cost 4x the query
        itself; BEGIN and ROLLBACK around it cost PostgreSQL 0.6 ms of 1.5
        (docs/benchmarks.md).
        """
        query = _ACTIVE_PROFILE if version is None else _PROFILE_VERSION
        with self.single_read_engine.connect() as conn:
            found = conn.execute(query, {"camera_id": camera_id, "version": version}).one_or_none()
        if found is None:
            raise NotFoundError(f"camera {camera_id!r} not found")
        active = found.active_version
        if found.version is None:  # the camera has no such version
            if version is None and active is None:
                raise NotFoundError(f"camera {camera_id!r} has no profile yet")
            wanted = version if version is not None else active
            raise NotFoundError(f"camera {camera_id!r} has no profile version {wanted}")
        return _version(found, active)

    def list_versions(
        self, camera_id: str, limit: int | None = None, offset: int = 0
    ) -> list[ProfileVersion]:
        with self._read() as s:
            camera = self._camera_row(s, camera_id)
            rows = s.scalars(
                select(ProfileVersionRow)
                .where(ProfileVersionRow.camera_id == camera_id)
                .order_by(ProfileVersionRow.version)
                .limit(limit)
                .offset(offset)
            ).all()
            return [_version(r, camera.active_version) for r in rows]

    def activate(self, camera_id: str, version: int, force: bool = False) -> ProfileVersion:
        """Make ``version`` the active one; a version of a rejected calibration only
        with ``force`` (ConflictError otherwise, naming the calibration)."""
        with self._write() as s:
            camera = self._camera_row(s, camera_id, lock=True)
            row = s.get(ProfileVersionRow, (camera_id, version))
            if row is None:
                raise NotFoundError(f"camera {camera_id!r} has no profile version {version}")
            if not force and row.calibration_id is not None:
                job = s.get(CalibrationRow, row.calibration_id)
                if job is not None and job.status == REJECTED:
                    raise ConflictError(
                        f"profile version {version} comes from calibration {job.id}, which "
                        f"the quality gate rejected ({job.error}); activate it with force "
                        "to serve it anyway"
                    )
            camera.active_version = version
            return _version(row, version)

    # -- verifications ------------------------------------------------------------
    def add_verification(
        self,
        camera_id: str,
        profile_version: int,
        input_kind: str,
        result: dict[str, Any],
    ) -> Verification:
        """Store a drift check (``result`` has ``verdict``, ``rms`` and ``max_rms_px``)."""

        def work(s: Session) -> VerificationRow:
            self._camera_row(s, camera_id, lock=True)  # 404 if deleted meanwhile
            row = _verification_row(
                uuid.uuid4().hex, camera_id, profile_version, input_kind, result
            )
            s.add(row)
            s.flush()
            return row

        return _verification(self._transact(work))

    def get_verification(self, camera_id: str, vid: str) -> Verification | None:
        """The stored check ``vid`` of a camera; None if there is none (yet)."""
        with self._read() as s:
            self._camera_row(s, camera_id)
            row = s.get(VerificationRow, vid)
            return None if row is None or row.camera_id != camera_id else _verification(row)

    def succeed_verification(self, claim: Claim, result: dict[str, Any]) -> bool:
        """End a verification job: store its check (under the job's id) and end the job
        succeeded, in one transaction; the job's uploads, no longer needed, go with it
        (as a synchronous check keeps none).

        Returns False when ``claim`` no longer holds the job (its camera deleted, the
        job cancelled or taken over meanwhile): nothing is stored then.
        """

        def work(s: Session) -> bool:
            row = self._lock_held(s, claim)
            if row is None:
                return False
            version = int(row.options["profile_version"])
            s.add(_verification_row(row.id, row.camera_id, version, row.input_kind, result))
            row.status = SUCCEEDED
            row.stage = "done"
            row.fraction = 1.0
            row.result = {k: result[k] for k in ("verdict", "rms", "max_rms_px")}
            row.error = None
            row.profile_version = version
            row.lease_expires_at = None
            row.updated_at = utcnow()
            shas = select(CalibrationInputRow.sha256).where(
                CalibrationInputRow.calibration_id == row.id
            )
            mine = set(s.scalars(shas).all())
            s.execute(
                delete(CalibrationInputRow).where(CalibrationInputRow.calibration_id == row.id)
            )
            s.flush()
            unused = select(CalibrationInputRow.sha256)
            for table in (DetectionRow, BlobRow):
                s.execute(delete(table).where(table.sha256.in_(mine), table.sha256.not_in(unused)))
            return True

        return self._transact(work)

    def list_verifications(self, camera_id: str, limit: int = 100) -> list[Verification]:
        """The camera's checks, newest first."""
        with self._read() as s:
            self._camera_row(s, camera_id)
            rows = s.scalars(
                select(VerificationRow)
                .where(VerificationRow.camera_id == camera_id)
                .order_by(VerificationRow.created_at.desc(), VerificationRow.id)
                .limit(limit)
            ).all()
            return [_verification(r) for r in rows]

    # -- calibrations -------------------------------------------------------------
    def create_calibration(
        self,
        camera_id: str,
        options: dict[str, Any],
        input_kind: str,
        uploads: Sequence[Upload] = (),
        inputs_from: str | None = None,
        limits: QueueLimits | None = None,
        kind: str = CALIBRATION,
    ) -> Calibration:
        """Queue a job (a calibration, or a verification with ``kind``) with its inputs
        stored (by sha256) in the same transaction.

        ``inputs_from`` reuses the inputs of an earlier calibration of the same
        camera instead of ``uploads`` (refitting another model needs no upload).

        Raises:
            TooManyJobsError: the camera has ``limits.max_per_camera`` live jobs.
            QueueFullError: ``limits.max_queued`` jobs are queued already.
        """
        now = utcnow()
        cid = uuid.uuid4().hex

        def work(s: Session) -> None:
            self._camera_row(s, camera_id, lock=True)
            if limits is not None:
                self._check_camera_jobs(s, camera_id, limits)
            stored_kind = input_kind
            if inputs_from is not None:
                source = s.get(CalibrationRow, inputs_from)
                if source is None or source.camera_id != camera_id or source.kind != CALIBRATION:
                    raise NotFoundError(
                        f"calibration {inputs_from!r} of camera {camera_id!r} not found"
                    )
                stored_kind = source.input_kind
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
                options=options,
                input_kind=stored_kind,
                stage="queued",
                progress_done=0,
                progress_total=len(items) if stored_kind == "images" else 0,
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
        return self.get_calibration(cid, kind=kind)

    @staticmethod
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

    def get_calibration(
        self, cid: str, with_data: bool = False, kind: str | None = CALIBRATION
    ) -> Calibration:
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
            key = detection_key(row.options) if row.input_kind == "images" else None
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
            return Calibration(
                row.id,
                row.camera_id,
                row.status,
                dict(row.options),
                row.input_kind,
                row.stage,
                row.progress_done,
                row.progress_total,
                row.fraction,
                row.result,
                row.error,
                row.profile_version,
                row.attempts,
                _aware(row.created_at),
                _aware(row.updated_at),
                _aware(row.queued_at),
                None if row.started_at is None else _aware(row.started_at),
                row.server_id,
                inputs,
                {sha: res for sha, res in det_rows},
                row.kind,
            )

    def list_calibrations(
        self, camera_id: str, limit: int | None = None, offset: int = 0
    ) -> list[Calibration]:
        """The camera's calibrations, oldest first (``limit`` of them from ``offset``)."""
        with self._read() as s:
            self._camera_row(s, camera_id)
            ids = s.scalars(
                select(CalibrationRow.id)
                .where(CalibrationRow.camera_id == camera_id, CalibrationRow.kind == CALIBRATION)
                .order_by(CalibrationRow.created_at, CalibrationRow.id)
                .limit(limit)
                .offset(offset)
            ).all()
        return [self.get_calibration(cid) for cid in ids]

    def load_inputs(self, cid: str) -> list[StoredInput]:
        """The stored inputs with their bytes, each checked against its sha256."""
        inputs = self.get_calibration(cid, with_data=True, kind=None).inputs
        for item in inputs:
            if item.data is None or sha256_hex(item.data) != item.sha256:
                raise RuntimeError(f"stored input {item.name!r} of job {cid} is corrupt")
        return inputs

    # -- the queue -----------------------------------------------------------------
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
            return Claim(row.id, server_id, row.attempts, row.kind)

    def queued(self) -> int:
        """Jobs waiting in the queue (of every server)."""
        with self._read() as s:
            n = s.scalar(select(func.count()).where(CalibrationRow.status == QUEUED))
        return int(n or 0)

    @staticmethod
    def _held(claim: Claim) -> Any:
        """The SQL condition that ``claim`` still holds its job."""
        return (
            (CalibrationRow.id == claim.cid)
            & (CalibrationRow.status == RUNNING)
            & (CalibrationRow.server_id == claim.server_id)
            & (CalibrationRow.attempts == claim.attempt)
        )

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
                    .where(self._held(claim))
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
            s.execute(update(CalibrationRow).where(self._held(claim)).values(**values))

    def get_detection(self, sha: str, target: str) -> dict[str, Any] | None:
        """The stored detection of an image (by content) for a target description."""
        with self._read() as s:
            row = s.get(DetectionRow, (sha, target))
            return None if row is None else row.result

    def put_detection(self, sha: str, target: str, result: dict[str, Any]) -> None:
        """Store a detection of an image for a target (its record without a name)."""
        try:
            with self._write() as s:
                if s.get(DetectionRow, (sha, target)) is None:
                    s.add(DetectionRow(sha256=sha, target=target, result=result))
        except IntegrityError:
            pass  # stored meanwhile by another job: detections are deterministic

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
            row = self._lock_held(s, claim)
            if row is None:
                return None
            version = self._insert_version(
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

    def _lock_held(self, s: Session, claim: Claim) -> CalibrationRow | None:
        """Lock the job's camera and the job's row, if ``claim`` still holds the job (else
        None: its camera deleted, the job cancelled or taken over meanwhile)."""
        camera_id = s.scalar(select(CalibrationRow.camera_id).where(CalibrationRow.id == claim.cid))
        if camera_id is None:
            return None
        # the camera's row first, then the job's: the order delete_camera locks them in
        self._camera_row(s, camera_id, lock=True)
        row = s.get(CalibrationRow, claim.cid, with_for_update=True)
        if row is None or (row.status, row.server_id, row.attempts) != (
            RUNNING,
            claim.server_id,
            claim.attempt,
        ):
            return None
        return row

    def fail(self, claim: Claim, reason: str, result: dict[str, Any] | None = None) -> bool:
        """End the job of ``claim`` failed with ``reason``; False if the claim was lost."""
        return self._end(claim, FAILED, reason, result)

    def _end(
        self, claim: Claim, status: str, reason: str, result: dict[str, Any] | None = None
    ) -> bool:
        with self._write() as s:
            done = s.execute(
                update(CalibrationRow)
                .where(self._held(claim))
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

    def cancel(self, cid: str, kind: str = CALIBRATION) -> Calibration:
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
        return self.get_calibration(cid, kind=kind)

    def requeue(
        self, cid: str, limits: QueueLimits | None = None, kind: str = CALIBRATION
    ) -> Calibration:
        """Put a failed or cancelled job back in the queue (its inputs are already stored)."""

        def work(s: Session) -> None:
            camera_id = s.scalar(
                select(CalibrationRow.camera_id).where(
                    CalibrationRow.id == cid, CalibrationRow.kind == kind
                )
            )
            if camera_id is None:
                raise NotFoundError(f"{kind} {cid!r} not found")
            self._camera_row(s, camera_id, lock=True)  # the camera first, as everywhere
            row = s.get(CalibrationRow, cid, with_for_update=True)
            if row is None:  # deleted with its camera meanwhile
                raise NotFoundError(f"{kind} {cid!r} not found")
            if row.status not in RETRYABLE_STATES:
                raise ConflictError(
                    f"{kind} {cid} is {row.status}; only a failed or cancelled one can be retried"
                )
            if limits is not None:
                self._check_camera_jobs(s, camera_id, limits)
                self._check_queue(s, limits)
            self._to_queue(row, "queued", utcnow())
            row.attempts_at_retry = row.attempts  # a fresh budget of automatic restarts
            row.error = None
            row.result = None

        self._transact(work)
        return self.get_calibration(cid, kind=kind)

    @staticmethod
    def _to_queue(row: CalibrationRow, stage: str, now: dt.datetime) -> None:
        row.status = QUEUED
        row.stage = stage
        row.server_id = None
        row.progress_done = 0
        row.fraction = 0.0
        row.started_at = None
        row.lease_expires_at = None
        row.queued_at = now
        row.updated_at = now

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
                self._to_queue(row, RELEASED_STAGE, now)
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
                fresh = (now - _aware(server.heartbeat_at)).total_seconds() <= lease_seconds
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
                expired = job.lease_expires_at is None or _aware(job.lease_expires_at) < now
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
                    self._to_queue(job, TAKEN_OVER_STAGE, now)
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
