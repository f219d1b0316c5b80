"""Calibration jobs: ``POST /cameras/{id}/calibrations``, ``GET /calibrations/{cid}``, retry, cancel.

A submission is checked whole (inputs parsed, per-job bounds on images, pixels
and points) before it is stored and queued; the queue's bounds answer 429 (one
camera's live jobs) or 503 (the whole queue), both with ``Retry-After``.
"""

from __future__ import annotations

import re
from collections import Counter
from typing import Annotated, Any

from fastapi import APIRouter, File, Form, Path, Query, Response, UploadFile
from numpy.typing import NDArray

from calib.detect import (
    DEFAULT_TARGET,
    TARGETS,
    Target,
    common_image_size,
    decode_image,
    make_target,
)
from calib.modelkeys import MAX_KEY_LENGTH, parse_model_key
from calib.pointsfile import PointsFile, parse_points
from calib.refine import parse_fix
from calib.results import without_arrays
from service.api.cameras import ERRORS, CameraPath
from service.deps import JobsDep, MetricsDep, PageQuery, SettingsDep, StoreDep
from service.errors import NotFoundError, TooLargeError, UnprocessableError
from service.handlers import public_detail
from service.imageinfo import check_image_pixels
from service.records import InputKind, Job, QueueLimits, Upload
from service.schemas import (
    CalibrationAccepted,
    CalibrationPublic,
    CalibrationSummary,
    DetectionPublic,
    ErrorBody,
    Progress,
)
from service.settings import Settings

router = APIRouter(tags=["calibrations"])

CalibrationPath = Annotated[str, Path(pattern=r"^[0-9a-f]{32}$", description="calibration id")]
QUEUE_ERRORS: dict[int | str, dict[str, Any]] = {
    429: {"model": ErrorBody, "description": "the camera has too many live jobs (Retry-After)"},
    503: {"model": ErrorBody, "description": "the queue is full or the database is down"},
}
_UPLOAD_ERRORS = {**ERRORS, 413: {"model": ErrorBody}, **QUEUE_ERRORS}


def queue_limits(settings: Settings) -> QueueLimits:
    return QueueLimits(
        settings.max_queued_jobs, settings.max_jobs_per_camera, settings.job_retry_after_seconds
    )


#: The target fields of a form with images (calibrations, verifications).
TargetForm = Annotated[
    str | None,
    Form(
        pattern=f"^({'|'.join(TARGETS)})$",
        description=f"the calibration target: {', '.join(TARGETS)} (default {DEFAULT_TARGET})",
    ),
]
PatternForm = Annotated[
    str | None,
    Form(
        max_length=16,
        description="COLSxROWS as OpenCV takes it: inner corners of a chessboard (9x6), "
        "squares of a ChArUco board (11x8), circles of a grid (4x11)",
    ),
]
SquareForm = Annotated[
    float | None,
    Form(
        gt=0,
        allow_inf_nan=False,
        description="square side (chessboard, ChArUco) or circle spacing (grids)",
    ),
]
MarkerForm = Annotated[
    float | None,
    Form(gt=0, allow_inf_nan=False, description="ChArUco marker side (square's units)"),
]
DictionaryForm = Annotated[
    str | None,
    Form(max_length=32, description="ChArUco dictionary, OpenCV's name: DICT_5X5_100, ..."),
]


LegacyForm = Annotated[
    bool,
    Form(description="ChArUco board drawn by OpenCV before 4.6 (layout of even row counts)"),
]


def target_of_form(
    target: str | None,
    pattern: str | None,
    square_size: float | None,
    marker_size: float | None,
    dictionary: str | None,
    legacy: bool = False,
) -> Target:
    """The target a form with images describes (422 naming what is missing or wrong)."""
    if pattern is None or square_size is None:
        raise UnprocessableError("'pattern' (like 9x6) and 'square_size' are required with images")
    return make_target(
        target or DEFAULT_TARGET, pattern, square_size, marker_size, dictionary, legacy
    )


def check_model(model: str, segments: int) -> str:
    """The model key, validated by the one grammar (:mod:`calib.modelkeys`): a bad
    key or K is a 422 naming it."""
    spec = parse_model_key(model, segments)
    return spec if isinstance(spec, str) else spec.key


_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def upload_name(given: str | None, default: str) -> str:
    """An uploaded file's name as it is kept (at most 255 characters; no control characters)."""
    name = (given or default)[:255]
    if _CONTROL.search(name):
        raise UnprocessableError(f"file name {name!r} has control characters")
    return name


def progress_of(job: Job) -> Progress:
    """A job's progress as the job bodies show it (calibrations and queued verifications)."""
    return Progress(
        stage=job.stage,
        images_done=job.progress_done,
        images_total=job.progress_total,
        fraction=job.fraction,
    )


def summary(job: Job) -> CalibrationSummary:
    return CalibrationSummary(
        id=job.id,
        camera_id=job.camera_id,
        status=job.status,
        options=job.options,
        input_kind=job.input_kind,
        inputs=len(job.inputs),
        progress=progress_of(job),
        verdict=(job.result or {}).get("verdict"),
        error=None if job.error is None else public_detail(job.error),
        profile_version=job.profile_version,
        attempts=job.attempts,
        created_at=job.created_at,
        updated_at=job.updated_at,
        started_at=job.started_at,
    )


def public(job: Job, arrays: bool = False) -> CalibrationPublic:
    """The job JSON; the per-point arrays of its result only with ``arrays``."""
    detections = []
    for item in job.inputs:
        det = job.detections.get(item.sha256) if job.input_kind == "images" else None
        corners = None if det is None else det.get("corners")
        detections.append(
            DetectionPublic(
                name=item.name,
                sha256=item.sha256,
                size=item.size,
                detected=None if det is None else corners is not None,
                image_size=None if det is None else list(det["image_size"]),
                corners=None if corners is None else len(corners),
                reason=None if det is None else public_detail(str(det.get("reason") or "")) or None,
            )
        )
    result = job.result if arrays or job.result is None else without_arrays(job.result)
    return CalibrationPublic(**summary(job).model_dump(), detections=detections, result=result)


def read_images(
    files: list[UploadFile],
    settings: Settings,
    max_images: int,
    what: str = "calibration",
    setting: str = "UNDISTORT_MAX_IMAGES",
    keep_pixels: int = 0,
) -> tuple[list[Upload], list[tuple[str, NDArray[Any]]] | None]:
    """The uploaded images of a job, each decoded once and checked (count, pixels per
    image and in all, one common size) before anything is stored.

    Args:
        max_images: the most images, and ``setting`` the variable that says so.
        what: the job's name in the errors ("calibration", "verification").
        keep_pixels: the decoded images are returned too while they hold at most this
            many pixels in all (a check answered at once); past it they are dropped.

    Returns:
        ``(uploads, decoded)``; ``decoded`` is None past ``keep_pixels``.
    """
    if len(files) > max_images:
        raise TooLargeError(
            f"{len(files)} images is over the limit of {max_images} per {what} ({setting})"
        )
    names = [upload_name(f.filename, f"image{i}") for i, f in enumerate(files)]
    repeated = {n: c for n, c in Counter(names).items() if c > 1}
    if repeated:
        given = ", ".join(f"{n!r} {c} times" for n, c in repeated.items())
        raise UnprocessableError(
            f"image file names must be distinct, as each names its view in the results: {given}"
        )
    uploads, sizes = [], []
    decoded: list[tuple[str, NDArray[Any]]] | None = []
    pixels = 0
    for name, f in zip(names, files, strict=True):
        data = f.file.read()
        if not data:
            raise UnprocessableError(f"image {name!r} is empty")
        check_image_pixels(data, name, settings.max_image_pixels)
        image = decode_image(data, name)
        sizes.append((name, (image.shape[1], image.shape[0])))
        pixels += image.shape[0] * image.shape[1]
        if pixels > settings.max_job_pixels:
            raise TooLargeError(
                f"the images up to {name!r} hold {pixels} pixels, over the limit of "
                f"{settings.max_job_pixels} per {what} (UNDISTORT_MAX_JOB_PIXELS)"
            )
        uploads.append(Upload(name, data))
        if decoded is not None and pixels <= keep_pixels:
            decoded.append((name, image))
        else:
            decoded = None
    common_image_size(sizes)  # 422 naming every size, before anything is stored
    return uploads, decoded


@router.post(
    "/cameras/{camera_id}/calibrations",
    status_code=202,
    responses=_UPLOAD_ERRORS,
)
def create_calibration(
    camera_id: CameraPath,
    store: StoreDep,
    jobs: JobsDep,
    settings: SettingsDep,
    metrics: MetricsDep,
    images: Annotated[list[UploadFile] | None, File(description="images of the target")] = None,
    points: Annotated[
        UploadFile | None, File(description="a points JSON file instead of images")
    ] = None,
    target: TargetForm = None,
    pattern: PatternForm = None,
    square_size: SquareForm = None,
    marker_size: MarkerForm = None,
    dictionary: DictionaryForm = None,
    legacy: LegacyForm = False,
    model: Annotated[str, Form(max_length=MAX_KEY_LENGTH)] = "piecewise",
    segments: Annotated[int, Form(ge=1, le=16)] = 2,
    inputs_from: Annotated[
        str | None,
        Form(pattern=r"^[0-9a-f]{32}$", description="refit the stored inputs of this calibration"),
    ] = None,
    fix: Annotated[
        str | None,
        Form(
            max_length=64,
            description="parameters to hold, comma-separated: skew, aspect, principal-point "
            "(default none: skew free)",
        ),
    ] = None,
    outlier_rejection: Annotated[
        bool, Form(description="reject corners beyond k robust sigmas and refit (default on)")
    ] = True,
) -> CalibrationAccepted:
    """Store the inputs and queue a calibration; poll ``GET /calibrations/{cid}``."""
    store.get_camera(camera_id)  # 404 before looking at the inputs
    given = [
        name
        for name, v in (("images", images), ("points", points), ("inputs_from", inputs_from))
        if v
    ]
    if len(given) != 1:
        raise UnprocessableError(
            "send exactly one of: 'images' files, one 'points' file, or 'inputs_from' "
            f"(got {given or 'none'})"
        )
    options: dict[str, object] = {
        "model": check_model(model, segments),
        "segments": segments,
        "fix": sorted(parse_fix(fix)),
        "outlier_rejection": outlier_rejection,
        # the job records the gate it is judged by (a retry is judged alike)
        "quality": dict(settings.quality_thresholds),
        "max_nfev": settings.calibration_max_evaluations,
    }
    uploads: list[Upload] = []
    kind: InputKind = "images"
    if inputs_from is not None:
        source = store.get_job(inputs_from)
        if source.camera_id != camera_id:
            raise NotFoundError(f"calibration {inputs_from!r} of camera {camera_id!r} not found")
        kind = source.input_kind
        if target is None and pattern is None:  # the same target unless another is given
            target = source.options.get("target", DEFAULT_TARGET)
            pattern = source.options.get("pattern")
            marker_size = marker_size or source.options.get("marker_size")
            dictionary = dictionary or source.options.get("dictionary")
            legacy = legacy or bool(source.options.get("legacy", False))
        square_size = square_size or source.options.get("square_size")
    if points is not None:
        kind = "points"
        data = points.file.read()
        name = upload_name(points.filename, "points.json")
        # 422/413 before anything is stored
        check_points(parse_points(data, name), settings, settings.max_images)
        uploads = [Upload(name, data)]
    elif kind == "images":
        board = target_of_form(target, pattern, square_size, marker_size, dictionary, legacy)
        options.update(board.to_dict())
        if images:
            uploads, _ = read_images(images, settings, settings.max_images)
    job = store.create_job(
        camera_id, options, kind, uploads, inputs_from=inputs_from, limits=queue_limits(settings)
    )
    jobs.wake()
    metrics.jobs.labels("queued").inc()
    return CalibrationAccepted(calibration_id=job.id, status="queued")


@router.get("/cameras/{camera_id}/calibrations", responses=ERRORS)
def list_calibrations(
    camera_id: CameraPath, store: StoreDep, page: PageQuery, response: Response
) -> list[CalibrationSummary]:
    """The camera's calibrations, oldest first, a page at a time (``Link: rel="next"``)."""
    jobs = store.list_calibrations(camera_id, limit=page.limit, offset=page.offset)
    page.link_next(response, len(jobs))
    return [summary(j) for j in jobs]


@router.get("/calibrations/{calibration_id}", responses=ERRORS)
def get_calibration(
    calibration_id: CalibrationPath,
    store: StoreDep,
    arrays: Annotated[
        bool,
        Query(
            description="include the per-point arrays (corners, residuals, outlier flags) of "
            "every fit; large"
        ),
    ] = False,
) -> CalibrationPublic:
    return public(store.get_job(calibration_id), arrays)


@router.post(
    "/calibrations/{calibration_id}/retry",
    status_code=202,
    responses={**ERRORS, 409: {"model": ErrorBody}, **QUEUE_ERRORS},
)
def retry_calibration(
    calibration_id: CalibrationPath,
    store: StoreDep,
    jobs: JobsDep,
    settings: SettingsDep,
    metrics: MetricsDep,
) -> CalibrationAccepted:
    """Queue a failed or cancelled calibration again, from its stored inputs."""
    job = store.requeue(calibration_id, queue_limits(settings))
    jobs.wake()
    metrics.jobs.labels("retried").inc()
    return CalibrationAccepted(calibration_id=job.id, status="queued")


@router.post(
    "/calibrations/{calibration_id}/cancel",
    responses={**ERRORS, 409: {"model": ErrorBody}},
)
def cancel_calibration(
    calibration_id: CalibrationPath, store: StoreDep, jobs: JobsDep, metrics: MetricsDep
) -> CalibrationPublic:
    """Cancel a queued or running calibration; its worker is stopped (on whichever server
    runs it) within ``UNDISTORT_JOB_POLL_SECONDS``, and nothing of it is stored."""
    job = store.cancel(calibration_id)
    jobs.wake()
    metrics.jobs.labels("cancelled").inc()
    return public(job)


def check_points(
    points: PointsFile,
    settings: Settings,
    max_views: int,
    what: str = "calibration",
    setting: str = "UNDISTORT_MAX_IMAGES",
) -> None:
    """The per-job bounds on a points file: views as images (``max_views``, the variable
    ``setting``), and all their points."""
    if len(points.views) > max_views:
        raise TooLargeError(
            f"{len(points.views)} views is over the limit of {max_views} per {what} ({setting})"
        )
    total = sum(len(v.image_points) for v in points.views)
    if total > settings.max_points:
        raise TooLargeError(
            f"the points file holds {total} image points, over the limit of "
            f"{settings.max_points} per {what} (UNDISTORT_MAX_POINTS)"
        )
