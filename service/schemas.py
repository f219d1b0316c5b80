"""Request and response bodies of the HTTP API (pydantic; Create / Public variants)."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from service.records import CheckVerdict, InputKind, Job, JobStatus, ProfileSource

#: What a camera id may look like (it is never used as a path). It starts with a letter
#: or digit, so "." and ".." (which clients resolve away in a URL path) are not ids.
CAMERA_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$"
#: The largest profile version (the database column is a 32-bit INTEGER).
MAX_VERSION = 2**31 - 1

CameraId = Annotated[
    str,
    Field(
        pattern=CAMERA_ID_PATTERN,
        description="1-64 of A-Z a-z 0-9 . _ -, the first a letter or digit",
    ),
]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
#: Text stored as given: no control characters but tab and newlines (PostgreSQL refuses NUL).
PLAIN_TEXT_PATTERN = r"^[^\x00-\x08\x0b\x0c\x0e-\x1f\x7f]*$"
#: Request bodies: unknown fields refused, no coercion ("1" or true is not a number).
STRICT = ConfigDict(extra="forbid", strict=True)
Point = Annotated[list[FiniteFloat], Field(min_length=2, max_length=2)]
#: Where points are: pixels of a camera matrix, or normalized coordinates.
PointSpace = Literal["pixels", "normalized"]


class ErrorBody(BaseModel):
    """Every error response: a stable code and a human-readable detail."""

    error: str
    detail: str


class CameraCreate(BaseModel):
    model_config = STRICT
    id: CameraId
    description: Annotated[str, Field(max_length=1000, pattern=PLAIN_TEXT_PATTERN)] = ""


class CameraPublic(BaseModel):
    id: str
    description: str
    created_at: dt.datetime
    active_version: int | None
    versions: int


class ProfileVersionPublic(BaseModel):
    version: int
    active: bool
    source: ProfileSource
    calibration_id: str | None
    sha256: str
    created_at: dt.datetime
    previous_version: int | None = Field(
        None, description="the version that was active when this one was added"
    )
    rejected: bool = Field(
        False,
        description="made by a calibration the quality gate rejected: stored for inspection, "
        "activated only with force",
    )
    warnings: list[str] = Field(
        default_factory=list,
        description="what of an imported document was left out, and why (PUT only)",
    )


class ActivateRequest(BaseModel):
    model_config = STRICT
    version: Annotated[int, Field(ge=1, le=MAX_VERSION)]
    force: bool = Field(
        False, description="activate a version whose calibration the quality gate rejected"
    )


class CalibrationAccepted(BaseModel):
    calibration_id: str
    status: JobStatus


class Progress(BaseModel):
    stage: str
    images_done: int = Field(description="images processed so far")
    images_total: int
    fraction: float = Field(description="0..1 of the whole job")


def progress_of(job: Job) -> Progress:
    """A job's progress as the job bodies show it (calibrations and queued verifications)."""
    return Progress(
        stage=job.stage,
        images_done=job.progress_done,
        images_total=job.progress_total,
        fraction=job.fraction,
    )


class DetectionPublic(BaseModel):
    name: str
    sha256: str
    size: int = Field(description="bytes uploaded")
    detected: bool | None = Field(description="None until the image is processed")
    image_size: list[int] | None = None
    corners: int | None = Field(
        None, description="number of target points found (corners or circle centres)"
    )
    reason: str | None = None


class CalibrationSummary(BaseModel):
    """A calibration in a list: its state, without the result and the per-image details
    (``GET /calibrations/{cid}`` has those; lists never embed heavy arrays)."""

    id: str
    camera_id: str
    status: JobStatus = Field(
        description="queued (waiting for a free worker on any server), running, or final: "
        "succeeded, rejected (the quality gate failed the fit; see error), failed (see "
        "error), cancelled"
    )
    options: dict[str, Any]
    input_kind: InputKind
    inputs: int = Field(description="number of uploaded inputs (images or one points file)")
    progress: Progress
    verdict: dict[str, Any] | None = Field(
        None,
        description="the quality gate's verdict on the chosen fit: status pass/warn/fail and "
        "reasons (check, level, value, threshold, message); fail ends the job 'rejected'",
    )
    error: str | None
    profile_version: int | None
    attempts: int = Field(
        description="starts so far: a job whose server died is taken over, up to "
        "UNDISTORT_JOB_MAX_ATTEMPTS"
    )
    created_at: dt.datetime
    updated_at: dt.datetime
    started_at: dt.datetime | None = Field(None, description="when the last attempt started")


class CalibrationPublic(CalibrationSummary):
    """One calibration with its result and what was found in each input."""

    detections: list[DetectionPublic]
    result: dict[str, Any] | None = Field(
        None,
        description="the calibration result (with the model-selection table for all/auto); "
        "its per-point arrays only with ?arrays=true",
    )


Row3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]
CameraMatrix = Annotated[
    list[Row3],
    Field(
        min_length=3,
        max_length=3,
        description="an explicit new camera matrix (3x3, rows) for the undistorted pixels, "
        "instead of the alpha query parameter",
    ),
]
#: Points per request (a body of that many is about 8 MiB, the points body limit).
MAX_POINTS = 500_000


class PointsRequest(BaseModel):
    model_config = STRICT
    points: Annotated[list[Point], Field(max_length=MAX_POINTS)]
    output: Literal["pixels", "normalized", "rays"] = Field(
        "pixels",
        description="undistorted pixels of the new camera matrix, normalized coordinates, or "
        "unit camera-frame rays [X, Y, Z] (every ray the lens sees, also at or beyond 90 "
        "degrees from the axis, which wide-angle lenses reach and no pixel can hold)",
    )
    camera_matrix: CameraMatrix | None = None


class DistortPointsRequest(BaseModel):
    model_config = STRICT
    points: Annotated[list[Point], Field(max_length=MAX_POINTS)]
    input: PointSpace = Field(
        "pixels", description="undistorted points in pixels of the new camera matrix, or normalized"
    )
    camera_matrix: CameraMatrix | None = None


class PointsResponse(BaseModel):
    points: list[list[float | None]] = Field(
        description="[u, v] (or [X, Y, Z] rays), nulls where not valid"
    )
    valid: list[bool]
    invalid: int = Field(0, description="how many points are not valid")
    message: str | None = Field(
        None,
        description="why points are not valid (beyond the lens's valid field, or rays at or "
        "beyond 90 degrees that only output=rays can give); null when all are",
    )
    version: int
    camera_matrix: list[list[float]] | None = Field(
        description="the camera matrix of the undistorted pixels (as GET maps with the same "
        "width, height and alpha serves it); null for normalized coordinates"
    )
    image_size: list[int] = Field(description="[width, height] of the distorted image")
    covered: list[bool] | None = Field(
        None,
        description="per point: its raw pixel (the input of undistort-points, the output of "
        "distort-points) is inside the region the calibration's corners covered, the field the "
        "profile is trusted over; null when the profile has no coverage (OpenCV/ROS imports)",
    )
    field: str | None = Field(
        None,
        description="how far from the axis the calibration's corners reached beside the image "
        "corners' angle, one line; null when the profile does not say",
    )


class Health(BaseModel):
    status: str


class Ready(Health):
    warnings: list[str] = Field(
        default_factory=list,
        description="configuration problems (say writes open while reads need a token)",
    )


class ModelErrorPublic(BaseModel):
    """The model's own error beside the noise-only uncertainty (docs/trust.md).

    How far the other candidate models that fit the same data (a ``model=all``
    calibration's usable fits) project from the chosen one over the data region,
    after the best-fitting rotation: per pixel the largest difference to any
    candidate, its median, p95 and max. Not measured without candidates (a
    single-model calibration, an imported profile).
    """

    measured: bool
    method: str | None = Field(description='"candidates"; null when not measured')
    median: float | None = Field(description="px")
    p95: float | None = Field(description="px")
    max: float | None = Field(description="px")
    worst: str | None = Field(description="the candidate of the max")
    region: str | None = Field(description='"data region" (or "image" when none is known)')
    candidates: dict[str, float] = Field(description="each candidate's largest difference, px")
    text: str = Field(description='the figures in words, or "not measured (no candidate fits)"')


class UncertaintyPublic(BaseModel):
    """Projection uncertainty at infinity over a grid (docs/conventions.md)."""

    camera_id: str
    version: int
    size: list[int] = Field(description="[width, height]")
    grid: list[int] = Field(description="[columns, rows]")
    pixels: list[list[float]] = Field(description="raw pixels, row by row")
    sigma: list[float | None] = Field(
        description="1 sigma worst-direction uncertainty per pixel (px); null: no ray"
    )
    covered: list[bool] = Field(description="inside the region the calibration data cover")
    extrapolated: list[bool] = Field(
        description="a value outside that region: extrapolated, not measured"
    )
    covers: str = Field(
        description="what the figure covers and what not (noise only; not the model's own "
        "error, a non-flat board or a changed camera)"
    )
    median_covered: float | None
    max_covered: float | None
    median: float | None
    max: float | None
    model_error: ModelErrorPublic = Field(
        description="the model's own error, which the noise-only sigma does not include"
    )


class DiffStats(BaseModel):
    median: float | None
    p95: float | None
    max: float | None


class DiffPublic(BaseModel):
    """The pixel difference of two profile versions after the best-fitting rotation."""

    camera_id: str
    from_version: int
    to_version: int
    size: list[int]
    grid: list[int]
    median: float | None = Field(description="px, over the image where both are valid")
    p95: float | None
    max: float | None
    covered: DiffStats | None = Field(
        description="the same over the region both calibrations' data cover"
    )
    fit_region: Literal["coverage", "image"]
    rotation_deg: float
    pixels: list[list[float]]
    difference: list[float | None]


class VerificationPublic(BaseModel):
    """A stored drift check: poses fitted with the profile fixed."""

    id: str
    camera_id: str
    profile_version: int
    verdict: CheckVerdict = Field(
        description="pass, fail, or inconclusive (model rule: too few or too weak views to tell)"
    )
    rule: Literal["model", "max_rms"] = Field(
        description="the decision rule: 'model' compares with what the profile's calibration "
        "predicts (noise level and parameter uncertainty, see drift); 'max_rms' a fixed RMS "
        "threshold (every check stored before the model rule)"
    )
    reason: str = Field(description="the verdict in words")
    rms: float = Field(description="RMS over all corners, px")
    rms_inliers: float | None = Field(
        None, description="RMS over the corners the calibration's outlier rule kept, px"
    )
    set_aside: int = Field(0, description="corners set aside by that rule")
    max_rms_px: float | None = Field(description="the max_rms rule's threshold; None: model")
    drift: dict[str, Any] | None = Field(
        None,
        description="the model rule's statistics: statistic (T/dof, 1 on average for an "
        "unchanged camera), dof, calibration_dof, p_value, alpha, coverage (share of the "
        "calibration's data region the corners cover), verdict, reason, change_px {median, "
        "max, sigma_at_max, at} (the estimated change of the projection over the data region "
        "after the best-fitting rotation, px) and regions [{region, points, rms, ratio, "
        "disagrees}] (the residuals by third of the image); None for checks stored before it "
        "or profiles without covariance",
    )
    input_kind: InputKind
    worst: dict[str, Any] = Field(description="{view, index, px} of the worst corner")
    per_view_rms: dict[str, float]
    views: list[dict[str, Any]]
    created_at: dt.datetime


class VerificationJobPublic(BaseModel):
    """A verification and its state: a job while queued or running, then its check.

    ``POST /verify`` answers a small check at once (201, the check itself) and queues
    a larger one (202, this); ``GET /cameras/{id}/verifications/{vid}`` shows either.
    """

    id: str = Field(description="the job's id, which the stored check keeps")
    camera_id: str
    status: JobStatus = Field(
        description="queued, running, or final: succeeded (the check is in "
        "'verification', its verdict pass or fail), failed (see error), cancelled"
    )
    profile_version: int = Field(description="the version checked against")
    max_rms_px: float | None = Field(description="a fixed threshold; None: the model rule")
    input_kind: InputKind
    progress: Progress | None = Field(description="the job's; None for a check answered at once")
    error: str | None
    attempts: int = Field(description="starts so far (0: answered at once)")
    created_at: dt.datetime
    updated_at: dt.datetime
    started_at: dt.datetime | None = None
    verification: VerificationPublic | None = Field(
        None, description="the check once stored: the body of a synchronous POST /verify"
    )


#: Where plane points go: raw pixels to plane millimetres, or back.
PlaneDirection = Literal["undistort", "distort"]


class PlaneChange(BaseModel):
    """One re-estimation of a plane under another profile version."""

    version: int = Field(description="the profile version it was estimated under")
    from_version: int = Field(description="the version the plane was of before")
    at: dt.datetime
    change: dict[str, Any] | None = Field(
        None,
        description="how far the plane moved, mm at its corners (calib.planes.plane_change); "
        "null when the view gave no pose",
    )
    rms_px: float | None = Field(None, description="the view's RMS under the new version, px")
    error: str | None = Field(
        None, description="why the view gave no pose under that version (the pose was kept)"
    )
    reason: str | None = Field(None, description="that error's reason name (too_few_points, ...)")


class PlaneSummary(BaseModel):
    """A measurement plane in a list."""

    camera_id: str
    name: str
    profile_version: int = Field(description="the profile version the pose was estimated with")
    current: bool = Field(
        description="the pose is of the camera's active version (false: its last "
        "re-estimation gave no pose, see failure)"
    )
    failure: str | None = Field(
        description="why the view gave no pose under the active version; the pose kept is "
        "of profile_version"
    )
    thickness: float = Field(description="mm the plane lies below the target's face")
    rms_px: float = Field(description="RMS of the view's points under the pose, px")
    n_points: int
    ambiguity: str | None = Field(
        description="why the target's orientation may be ambiguous (a symmetric board), or null"
    )
    region: list[float] = Field(
        description="[X0, Y0, X1, Y1], mm: the rectangle of the plane its target covered"
    )
    created_at: dt.datetime
    updated_at: dt.datetime


class PlanePublic(PlaneSummary):
    """A measurement plane: its pose (camera-from-plane, mm), uncertainty and history."""

    rvec: list[float] = Field(description="Rodrigues rotation, camera-from-plane")
    tvec: list[float] = Field(description="translation, camera-from-plane, mm")
    covariance: list[list[float]] = Field(
        description="6x6 covariance of (rvec, tvec) (rad, mm), from the view's residuals"
    )
    image_size: list[int] = Field(description="[width, height] of the view")
    mm_per_pixel: float | None = Field(
        description="mm of the plane per raw pixel at the image centre (null: its ray misses)"
    )
    input_kind: InputKind
    target: dict[str, Any] | None = Field(description="the target found in the image, if any")
    max_rms_px: float | None = Field(description="the RMS threshold asked for (null: default)")
    history: list[PlaneChange] = Field(description="re-estimations, oldest first")


class PlanePointsRequest(BaseModel):
    model_config = STRICT
    points: Annotated[list[Point], Field(max_length=MAX_POINTS)]
    direction: PlaneDirection = Field(
        "undistort",
        description="undistort: raw pixels (u, v) to plane points (X, Y) in mm; distort: "
        "plane points in mm to raw pixels",
    )
    sigma: bool = Field(
        True,
        description="give each point's 1 sigma uncertainty (needs a profile with a covariance)",
    )


class PlanePointsResponse(BaseModel):
    points: list[list[float | None]] = Field(
        description="mm (undistort) or raw pixels (distort); null where not valid"
    )
    sigma: list[list[float | None]] | None = Field(
        description="1 sigma per coordinate, in the output's units, from the profile's and "
        "the pose's covariances; null when not asked for"
    )
    valid: list[bool] = Field(
        description="the ray meets the plane in front of the camera (undistort), or the point "
        "projects inside the lens model's valid region (distort)"
    )
    direction: PlaneDirection
    version: int = Field(description="the profile version of the plane")
    plane: str
