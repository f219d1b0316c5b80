"""Drift checks: stored at once (``POST /verify``) or at the end of a verification job."""

from __future__ import annotations

import uuid
from typing import Any, cast

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from service.db import BlobRow, CalibrationInputRow, DetectionRow, VerificationRow, utcnow
from service.records import SUCCEEDED, CheckVerdict, Claim, InputKind, StoredVerification
from service.store.base import StoreBase, aware, camera_row
from service.store.queue import lock_held


def _verification_row(
    vid: str, camera_id: str, profile_version: int, input_kind: str, result: dict[str, Any]
) -> VerificationRow:
    return VerificationRow(
        id=vid,
        camera_id=camera_id,
        profile_version=profile_version,
        verdict=str(result["verdict"]),
        rms=float(result["rms"]),
        max_rms_px=None if result.get("max_rms_px") is None else float(result["max_rms_px"]),
        input_kind=input_kind,
        result=result,
        created_at=utcnow(),
    )


def _verification(row: VerificationRow) -> StoredVerification:
    return StoredVerification(
        row.id,
        row.camera_id,
        row.profile_version,
        cast(CheckVerdict, row.verdict),
        row.rms,
        row.max_rms_px,
        cast(InputKind, row.input_kind),
        row.result,
        aware(row.created_at),
    )


class Verifications(StoreBase):
    """The stored drift checks of the cameras."""

    def add_verification(
        self,
        camera_id: str,
        profile_version: int,
        input_kind: InputKind,
        result: dict[str, Any],
    ) -> StoredVerification:
        """Store a drift check (``result`` has ``verdict``, ``rms`` and ``max_rms_px``,
        None under the model rule)."""

        def work(s: Session) -> VerificationRow:
            camera_row(s, camera_id, lock=True)  # 404 if deleted meanwhile
            row = _verification_row(
                uuid.uuid4().hex, camera_id, profile_version, input_kind, result
            )
            s.add(row)
            s.flush()
            return row

        return _verification(self._transact(work))

    def get_verification(self, camera_id: str, vid: str) -> StoredVerification | None:
        """The stored check ``vid`` of a camera; None if there is none (yet)."""
        with self._read() as s:
            camera_row(s, camera_id)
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
            row = lock_held(s, claim)
            if row is None:
                return False
            version = int(row.options["profile_version"])
            s.add(_verification_row(row.id, row.camera_id, version, row.input_kind, result))
            row.status = SUCCEEDED
            row.stage = "done"
            row.fraction = 1.0
            row.result = {k: result.get(k) for k in ("verdict", "rms", "max_rms_px")}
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

    def list_verifications(self, camera_id: str, limit: int = 100) -> list[StoredVerification]:
        """The camera's checks, newest first."""
        with self._read() as s:
            camera_row(s, camera_id)
            rows = s.scalars(
                select(VerificationRow)
                .where(VerificationRow.camera_id == camera_id)
                .order_by(VerificationRow.created_at.desc(), VerificationRow.id)
                .limit(limit)
            ).all()
            return [_verification(r) for r in rows]
