"""What the store keeps and hands out: the records and the job vocabulary.

Plain frozen dataclasses and ``Literal`` vocabularies, imported by the store, the
job runner, the routes and the schemas alike (each vocabulary is written once,
here). Nothing here touches the database.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field
from typing import Any, Final, Literal, get_args

#: A job's state; ``queued`` and ``running`` are the live ones, the others are final.
JobStatus = Literal["queued", "running", "succeeded", "rejected", "failed", "cancelled"]
QUEUED: Final = "queued"
RUNNING: Final = "running"
SUCCEEDED: Final = "succeeded"
#: A job whose fit the quality gate failed: it ended, its profile version is stored
#: for inspection but not activated (activation needs ``force``).
REJECTED: Final = "rejected"
FAILED: Final = "failed"
CANCELLED: Final = "cancelled"
JOB_STATES: tuple[JobStatus, ...] = get_args(JobStatus)
LIVE_STATES: tuple[JobStatus, ...] = (QUEUED, RUNNING)
#: States a job can be retried from (``POST /calibrations/{cid}/retry``).
RETRYABLE_STATES: tuple[JobStatus, ...] = (FAILED, CANCELLED)
#: The stage of a job put back in the queue because its server stopped or died.
RELEASED_STAGE = "requeued: server stopped"
TAKEN_OVER_STAGE = "requeued: lease expired"
CANCELLED_REASON = "cancelled by request"

#: A job's kind: a calibration makes a profile version; a verification stores a drift check.
JobKind = Literal["calibration", "verification"]
CALIBRATION: Final = "calibration"
VERIFICATION: Final = "verification"

#: What a job's inputs are: images of a target, or one points file.
InputKind = Literal["images", "points"]
IMAGES: Final = "images"
POINTS: Final = "points"

#: Where a profile version came from.
ProfileSource = Literal["calibration", "import"]
#: A drift check's verdict.
CheckVerdict = Literal["pass", "fail", "inconclusive"]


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
    source: ProfileSource
    calibration_id: str | None
    created_at: dt.datetime
    active: bool
    #: the version that was active when this one was added
    previous_version: int | None = None
    #: made by a calibration the quality gate rejected (activated only with force)
    rejected: bool = False


@dataclass(frozen=True)
class StoredVerification:
    """One stored drift check (``result`` is :meth:`calib.checks.verify.Verification.to_dict`)."""

    id: str
    camera_id: str
    profile_version: int
    verdict: CheckVerdict
    rms: float
    #: the fixed threshold of the ``max_rms`` rule; None under the ``model`` rule
    max_rms_px: float | None
    input_kind: InputKind
    result: dict[str, Any]
    created_at: dt.datetime


@dataclass(frozen=True)
class Upload:
    """One uploaded job input before it is stored."""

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
    #: what the job is: what its worker runs
    kind: JobKind = CALIBRATION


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
class Job:
    """A job of the queue: a calibration, or (``kind`` :data:`VERIFICATION`) a queued
    drift check, whose ``options`` name its target, threshold and profile version."""

    id: str
    camera_id: str
    status: JobStatus
    options: dict[str, Any]
    input_kind: InputKind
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
    kind: JobKind = CALIBRATION


@dataclass(frozen=True)
class StoredPlane:
    """A measurement plane of a camera as stored.

    ``document`` is :meth:`calib.planes.Plane.to_dict`; ``options`` how it was
    estimated (:class:`service.planes.PlaneOptions`); ``history`` its
    re-estimations under other profile versions, oldest first (each has
    ``version``, ``from_version``, ``at`` and either ``change`` or ``error``);
    ``failure`` why the last re-estimation gave no pose (the pose kept is of
    ``profile_version``), else None.
    """

    camera_id: str
    name: str
    document: dict[str, Any]
    sha256: str
    options: dict[str, Any]
    profile_version: int
    history: list[dict[str, Any]]
    failure: str | None
    created_at: dt.datetime
    updated_at: dt.datetime
