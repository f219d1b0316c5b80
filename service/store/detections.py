"""The detection cache: a target found in an image, kept per image content and target."""

from __future__ import annotations

from typing import Any

from sqlalchemy.exc import IntegrityError

from service.db import DetectionRow
from service.store.base import StoreBase


class Detections(StoreBase):
    """Detections are deterministic: one per (image sha256, target description)."""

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
