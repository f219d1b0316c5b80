"""Cameras and their profile versions, numbered without gaps or duplicates.

The camera row is locked (``SELECT ... FOR UPDATE`` on PostgreSQL, ``BEGIN
IMMEDIATE`` on SQLite) before the next number is taken, and the (camera,
version) primary key is the backstop, with a retry (:meth:`StoreBase._transact`).
"""

from __future__ import annotations

from typing import Any, cast

from sqlalchemy import Row, bindparam, delete, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from service.db import (
    BlobRow,
    CalibrationInputRow,
    CalibrationRow,
    CameraRow,
    DetectionRow,
    PlaneRow,
    ProfileVersionRow,
    VerificationRow,
    utcnow,
)
from service.errors import ConflictError, NotFoundError
from service.records import REJECTED, Camera, ProfileSource, ProfileVersion
from service.store.base import StoreBase, aware, camera_row, sha256_hex
from service.store.planes import replan


def camera_record(row: CameraRow, versions: int = 0) -> Camera:
    return Camera(row.id, row.description, aware(row.created_at), row.active_version, versions)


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


def version_record(
    row: ProfileVersionRow | Row[Any], active: int | None, rejected: bool = False
) -> ProfileVersion:
    """The public record of a version from its ORM row or a row of its columns."""
    return ProfileVersion(
        row.camera_id,
        row.version,
        row.document,
        row.sha256,
        cast(ProfileSource, row.source),
        row.calibration_id,
        aware(row.created_at),
        row.version == active,
        row.previous_version,
        rejected,
    )


def _rejected_by(s: Session, row: ProfileVersionRow) -> CalibrationRow | None:
    """The calibration the quality gate rejected that made this version, if one did."""
    if row.calibration_id is None:
        return None
    job = s.get(CalibrationRow, row.calibration_id)
    return job if job is not None and job.status == REJECTED else None


def _refuse_rejected(s: Session, row: ProfileVersionRow) -> None:
    job = _rejected_by(s, row)
    if job is not None:
        raise ConflictError(
            f"profile version {row.version} comes from calibration {job.id}, which "
            f"the quality gate rejected ({job.error}); activate it with force "
            "to serve it anyway"
        )


def insert_version(
    s: Session,
    camera_id: str,
    document: str,
    source: ProfileSource,
    calibration_id: str | None,
    activate: bool = True,
) -> ProfileVersionRow:
    """Add the camera's next version (its row locked first) in the transaction ``s``."""
    camera = camera_row(s, camera_id, lock=True)
    last = s.scalar(
        select(func.max(ProfileVersionRow.version)).where(ProfileVersionRow.camera_id == camera_id)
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
    if activate:
        replan(s, camera_id, row)
    return row


class Profiles(StoreBase):
    """Cameras and profile versions."""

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
        return camera_record(row)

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
            return [camera_record(r, counts.get(r.id, 0)) for r in rows]

    def get_camera(self, camera_id: str) -> Camera:
        with self._read() as s:
            row = camera_row(s, camera_id)
            n = s.scalar(select(func.count()).where(ProfileVersionRow.camera_id == camera_id))
            return camera_record(row, int(n or 0))

    def delete_camera(self, camera_id: str) -> None:
        """Delete a camera with its versions, jobs, checks and now unused uploads."""
        with self._write() as s:
            row = camera_row(s, camera_id, lock=True)
            cids = select(CalibrationRow.id).where(CalibrationRow.camera_id == camera_id)
            s.execute(
                delete(CalibrationInputRow).where(CalibrationInputRow.calibration_id.in_(cids))
            )
            s.execute(delete(CalibrationRow).where(CalibrationRow.camera_id == camera_id))
            s.execute(delete(ProfileVersionRow).where(ProfileVersionRow.camera_id == camera_id))
            s.execute(delete(VerificationRow).where(VerificationRow.camera_id == camera_id))
            s.execute(delete(PlaneRow).where(PlaneRow.camera_id == camera_id))
            s.delete(row)
            s.flush()
            used = select(CalibrationInputRow.sha256)
            s.execute(delete(DetectionRow).where(DetectionRow.sha256.not_in(used)))
            s.execute(delete(BlobRow).where(BlobRow.sha256.not_in(used)))

    # -- profile versions -------------------------------------------------------
    def add_profile_version(
        self,
        camera_id: str,
        document: str,
        source: ProfileSource,
        calibration_id: str | None = None,
    ) -> ProfileVersion:
        """Store ``document`` as the camera's next version and make it active."""
        row = self._transact(
            lambda s: insert_version(s, camera_id, document, source, calibration_id)
        )
        return version_record(row, row.version)

    def get_profile(self, camera_id: str, version: int | None = None) -> ProfileVersion:
        """The active version (or ``version``) of a camera's profile.

        One prepared statement (the camera joined with the version), outside a
        transaction, its row read as it is: every request that serves a profile
        (maps, images, points) starts here. An ORM session cost more than the
        query itself, and BEGIN and ROLLBACK around it are two more round trips
        on PostgreSQL (figures in docs/benchmarks.md, "Figures behind the code").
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
        return version_record(found, active)

    def list_versions(
        self, camera_id: str, limit: int | None = None, offset: int = 0
    ) -> list[ProfileVersion]:
        with self._read() as s:
            camera = camera_row(s, camera_id)
            rows = s.scalars(
                select(ProfileVersionRow)
                .where(ProfileVersionRow.camera_id == camera_id)
                .order_by(ProfileVersionRow.version)
                .limit(limit)
                .offset(offset)
            ).all()
            rejected = set(
                s.scalars(
                    select(CalibrationRow.id)
                    .where(CalibrationRow.camera_id == camera_id)
                    .where(CalibrationRow.status == REJECTED)
                ).all()
            )
            return [
                version_record(r, camera.active_version, r.calibration_id in rejected) for r in rows
            ]

    def activate(self, camera_id: str, version: int, force: bool = False) -> ProfileVersion:
        """Make ``version`` the active one; a version of a rejected calibration only
        with ``force`` (ConflictError otherwise, naming the calibration)."""
        with self._write() as s:
            camera = camera_row(s, camera_id, lock=True)
            row = s.get(ProfileVersionRow, (camera_id, version))
            if row is None:
                raise NotFoundError(f"camera {camera_id!r} has no profile version {version}")
            if not force:
                _refuse_rejected(s, row)
            if camera.active_version != version:
                camera.active_version = version
                replan(s, camera_id, row)
            return version_record(row, version, _rejected_by(s, row) is not None)

    def import_profile_version(self, camera_id: str, document: str) -> tuple[ProfileVersion, bool]:
        """Store an imported ``document`` as the active version, unless the camera has a
        version with this very document: that one is made active instead (a version of a
        rejected calibration is not: ConflictError). Returns ``(version, created)``."""

        def run(s: Session) -> tuple[ProfileVersionRow, bool]:
            camera = camera_row(s, camera_id, lock=True)
            same = s.scalars(
                select(ProfileVersionRow)
                .where(ProfileVersionRow.camera_id == camera_id)
                .where(ProfileVersionRow.sha256 == sha256_hex(document.encode()))
                .order_by(ProfileVersionRow.version.desc())
                .limit(1)
            ).first()
            if same is None:
                return insert_version(s, camera_id, document, "import", None), True
            _refuse_rejected(s, same)
            if camera.active_version != same.version:
                camera.active_version = same.version
                replan(s, camera_id, same)
            return same, False

        row, created = self._transact(run)
        return version_record(row, row.version), created
