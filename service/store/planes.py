"""Measurement planes: named per camera, replaced whole, estimated again when the profile changes.

A plane is written in one transaction under the camera's lock (create or replace
by name: never half written). Whatever makes another profile version active
(:func:`~service.store.profiles.insert_version`, ``activate``, an import of a
known document) calls :func:`replan` in its own transaction, so the planes of a
camera follow its active version with the version that activates it: each is
estimated again from its stored view (:func:`service.planes.reestimate`), the
change at its corners appended to its history; a plane whose view gives no pose
under the new version keeps its pose (and the version it is of) and says why.
"""

from __future__ import annotations

import json
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from calib.errors import CalibError
from calib.jsonsafe import json_safe
from calib.profiles import Profile
from service.db import PlaneRow, ProfileVersionRow, utcnow
from service.errors import ConflictError, NotFoundError
from service.planes import MAX_HISTORY, MAX_PLANES, reestimate, served_profile
from service.records import StoredPlane
from service.store.base import StoreBase, aware, camera_row, sha256_hex


def document_sha256(document: dict[str, Any]) -> str:
    """The hash of a plane's document (its maps' cache key and ETag)."""
    return sha256_hex(json.dumps(document, sort_keys=True, separators=(",", ":")).encode())


def _record(row: PlaneRow) -> StoredPlane:
    return StoredPlane(
        row.camera_id,
        row.name,
        row.document,
        row.sha256,
        row.options,
        row.profile_version,
        list(row.history),
        row.failure,
        aware(row.created_at),
        aware(row.updated_at),
    )


def _follow(
    s: Session, row: PlaneRow, version: ProfileVersionRow, profile: Profile | CalibError
) -> None:
    """Estimate one plane again under ``version`` (now active; ``profile`` its parsed
    document), in the transaction ``s``."""
    if row.profile_version == version.version:  # back to the version it is of
        row.failure = None
        return
    again = reestimate(profile, version.version, row.profile_version, row.document, row.options)
    row.history = [*row.history, again.entry][-MAX_HISTORY:]
    row.updated_at = utcnow()
    if again.plane is None:
        row.failure = f"profile version {version.version}: {again.entry['error']}"
        return
    row.document = json_safe(again.plane.to_dict())
    row.sha256 = document_sha256(row.document)
    row.profile_version = version.version
    row.failure = None


def replan(s: Session, camera_id: str, version: ProfileVersionRow) -> None:
    """Follow the camera's newly active ``version`` with every plane of the camera.

    Called in the transaction that makes ``version`` active, with the camera's row
    locked: the planes change with the active version or not at all.
    """
    rows = s.scalars(select(PlaneRow).where(PlaneRow.camera_id == camera_id)).all()
    if rows:
        profile = served_profile(version.document)
        for row in rows:
            _follow(s, row, version, profile)


class Planes(StoreBase):
    """The measurement planes of the cameras."""

    def put_plane(
        self,
        camera_id: str,
        name: str,
        document: dict[str, Any],
        options: dict[str, Any],
        profile_version: int,
    ) -> tuple[StoredPlane, bool]:
        """Create the camera's plane ``name``, or replace it whole (history and all);
        ``document`` was estimated under ``profile_version``. Returns ``(plane, created)``.

        When another version became active meanwhile, the plane is estimated again
        under it in the same transaction, as if it had been there when it changed.
        """

        def work(s: Session) -> tuple[PlaneRow, bool]:
            camera = camera_row(s, camera_id, lock=True)
            row = s.get(PlaneRow, (camera_id, name))
            created = row is None
            now = utcnow()
            if row is None:
                count = s.scalar(select(func.count()).where(PlaneRow.camera_id == camera_id))
                if int(count or 0) >= MAX_PLANES:
                    raise ConflictError(
                        f"camera {camera_id!r} has {count} planes, the most a camera may have: "
                        "delete one, or replace one by its name"
                    )
                row = PlaneRow(camera_id=camera_id, name=name, created_at=now)
                s.add(row)
            row.document = json_safe(document)
            row.sha256 = document_sha256(row.document)
            row.options = json_safe(options)
            row.profile_version = profile_version
            row.history = []
            row.failure = None
            row.updated_at = now
            active = camera.active_version
            if active is not None and active != profile_version:
                version = s.get(ProfileVersionRow, (camera_id, active))
                if version is not None:
                    _follow(s, row, version, served_profile(version.document))
            s.flush()
            return row, created

        row, created = self._transact(work)
        return _record(row), created

    def get_plane(self, camera_id: str, name: str) -> StoredPlane:
        with self._read() as s:
            camera_row(s, camera_id)
            row = s.get(PlaneRow, (camera_id, name))
            if row is None:
                raise NotFoundError(f"camera {camera_id!r} has no plane {name!r}")
            return _record(row)

    def list_planes(self, camera_id: str) -> list[StoredPlane]:
        """The camera's planes, by name."""
        with self._read() as s:
            camera_row(s, camera_id)
            rows = s.scalars(
                select(PlaneRow).where(PlaneRow.camera_id == camera_id).order_by(PlaneRow.name)
            ).all()
            return [_record(r) for r in rows]

    def delete_plane(self, camera_id: str, name: str) -> None:
        with self._write() as s:
            camera_row(s, camera_id, lock=True)
            row = s.get(PlaneRow, (camera_id, name))
            if row is None:
                raise NotFoundError(f"camera {camera_id!r} has no plane {name!r}")
            s.delete(row)
