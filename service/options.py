"""What a job is asked to do: one typed class per job kind.

The routes build them, the store keeps them as their flat JSON (:meth:`to_dict`,
as jobs have always been stored, so older rows read the same), and the worker
reads them back with :meth:`from_dict`, where the defaults of an older row's
missing fields are written once.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from calib.calibration.refine import MAX_NFEV
from calib.checks.drift import DEFAULT_ALPHA
from calib.errors import InvalidInputError
from calib.models.keys import DEFAULT_MODEL, DEFAULT_SEGMENTS
from calib.targets import Target, target_from_dict
from service.records import CALIBRATION, VERIFICATION, JobKind

#: The fields of a target's description (:meth:`calib.targets.base.Target.to_dict`).
TARGET_FIELDS = ("target", "pattern", "square_size", "marker_size", "dictionary", "legacy")


def _target_fields(data: dict[str, Any]) -> dict[str, Any]:
    return {k: data[k] for k in TARGET_FIELDS if k in data}


def _plain(value: Any) -> Any:
    """A field's value as its JSON holds it: a tuple as a list, a dict copied."""
    if isinstance(value, tuple):
        return list(value)
    return dict(value) if isinstance(value, dict) else value


@dataclass(frozen=True)
class _WithTarget:
    #: The target's description (empty for a points job).
    target: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The flat JSON the store keeps: each field given at construction, then the
        fields of the target's description."""
        own = {f.name: _plain(getattr(self, f.name)) for f in fields(self) if f.init}
        del own["target"]
        return own | self.target

    def board(self) -> Target:
        """The target the images show.

        Raises:
            InvalidInputError: the description is missing or malformed.
        """
        return target_from_dict(self.target)

    @property
    def detection_key(self) -> str | None:
        """The key of the job's stored detections: its target's description (None when
        it describes no valid target)."""
        if not self.target:
            return None
        try:
            return self.board().description
        except InvalidInputError:
            return None


@dataclass(frozen=True)
class CalibrationOptions(_WithTarget):
    """A calibration: the model asked for, what is held, and the gate it is judged by."""

    model: str = DEFAULT_MODEL
    segments: int = DEFAULT_SEGMENTS
    fix: tuple[str, ...] = ()
    outlier_rejection: bool = True
    #: The quality gate's thresholds at submission (a retry is judged alike).
    quality: dict[str, Any] = field(default_factory=dict)
    max_nfev: int = MAX_NFEV

    kind: JobKind = field(default=CALIBRATION, init=False, repr=False)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CalibrationOptions:
        return cls(
            target=_target_fields(data),
            model=str(data.get("model", DEFAULT_MODEL)),
            segments=int(data.get("segments", DEFAULT_SEGMENTS)),
            fix=tuple(data.get("fix") or ()),
            outlier_rejection=bool(data.get("outlier_rejection", True)),
            quality=dict(data.get("quality") or {}),
            max_nfev=int(data.get("max_nfev", MAX_NFEV)),
        )


@dataclass(frozen=True, kw_only=True)
class VerificationOptions(_WithTarget):
    """A queued drift check: the profile version it checks against and its threshold."""

    #: a fixed RMS threshold; None: the model rule (calib.checks.drift)
    max_rms_px: float | None = None
    alpha: float = DEFAULT_ALPHA
    profile_version: int

    kind: JobKind = field(default=VERIFICATION, init=False, repr=False)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> VerificationOptions:
        return cls(
            target=_target_fields(data),
            profile_version=int(data["profile_version"]),
            # jobs queued before the model rule hold a threshold; new ones may not
            max_rms_px=None if data.get("max_rms_px") is None else float(data["max_rms_px"]),
            alpha=float(data.get("alpha", DEFAULT_ALPHA)),
        )


JobOptions = CalibrationOptions | VerificationOptions


def options_of(kind: str, data: dict[str, Any]) -> JobOptions:
    """The typed options of a stored job of ``kind``."""
    if kind == VERIFICATION:
        return VerificationOptions.from_dict(data)
    return CalibrationOptions.from_dict(data)
