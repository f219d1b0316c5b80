"""Calibration jobs: ``POST /cameras/{id}/calibrations``, ``GET /calibrations/{cid}``, retry, cancel.

A submission is checked whole (inputs parsed, per-job bounds on images, pixels
and points) before it is stored and queued; the queue's bounds answer 429 (one
camera's live jobs) or 503 (the whole queue), both with ``Retry-After``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Annotated

from fastapi import APIRouter, File, Form, Query, Response, UploadFile

from calib.calibration.refine import parse_fix
from calib.calibration.results import without_arrays
from calib.models.keys import DEFAULT_MODEL, DEFAULT_SEGMENTS, MAX_KEY_LENGTH, MAX_SEGMENTS
from calib.targets import DEFAULT_TARGET
from calib.targets.views import MIN_VIEWS
from service.api.params import (
    ERRORS,
    JOB_ID_PATTERN,
    QUEUE_ERRORS,
    CalibrationPath,
    CameraPath,
    DictionaryForm,
    LegacyForm,
    MarkerForm,
    PatternForm,
    SquareForm,
    TargetForm,
    check_model,
    target_of_form,
)
from service.api.uploads import read_images, read_points
from service.deps import JobsDep, PageQuery, SettingsDep, StoreDep
from service.errors import NotFoundError, UnprocessableError
from service.handlers import public_detail
from service.options import CalibrationOptions
from service.records import IMAGES, POINTS, QUEUED, InputKind, Job, Upload
from service.schemas import (
    CalibrationAccepted,
    CalibrationPublic,
    CalibrationSummary,
    DetectionPublic,
    ErrorBody,
    progress_of,
)

router = APIRouter(tags=["calibrations"])

_UPLOAD_ERRORS = {**ERRORS, 413: {"model": ErrorBody}, **QUEUE_ERRORS}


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
        det = job.detections.get(item.sha256) if job.input_kind == IMAGES else None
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
    model: Annotated[str, Form(max_length=MAX_KEY_LENGTH)] = DEFAULT_MODEL,
    segments: Annotated[int, Form(ge=1, le=MAX_SEGMENTS)] = DEFAULT_SEGMENTS,
    inputs_from: Annotated[
        str | None,
        Form(pattern=JOB_ID_PATTERN, description="refit the stored inputs of this calibration"),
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
    options = CalibrationOptions(
        model=check_model(model, segments),
        segments=segments,
        fix=tuple(sorted(parse_fix(fix))),
        outlier_rejection=outlier_rejection,
        # the job records the gate it is judged by (a retry is judged alike)
        quality=dict(settings.quality_thresholds),
        max_nfev=settings.calibration_max_evaluations,
    )
    uploads: list[Upload] = []
    kind: InputKind = IMAGES
    if inputs_from is not None:
        source = store.get_job(inputs_from)
        if source.camera_id != camera_id:
            raise NotFoundError(f"calibration {inputs_from!r} of camera {camera_id!r} not found")
        kind = source.input_kind
        was = CalibrationOptions.from_dict(source.options).target
        if target is None and pattern is None:  # the same target unless another is given
            target = was.get("target", DEFAULT_TARGET)
            pattern = was.get("pattern")
            marker_size = marker_size or was.get("marker_size")
            dictionary = dictionary or was.get("dictionary")
            legacy = legacy or bool(was.get("legacy", False))
        square_size = square_size or was.get("square_size")
    if points is not None:
        kind = POINTS
        upload, _ = read_points(points, settings, settings.max_images)
        uploads = [upload]
    elif kind == IMAGES:
        board = target_of_form(target, pattern, square_size, marker_size, dictionary, legacy)
        options = replace(options, target=board.to_dict())
        if images:
            uploads, _ = read_images(images, settings, settings.max_images)
            if len(uploads) < MIN_VIEWS:  # refused at the door, not by a job that fails later
                raise UnprocessableError(
                    f"a calibration needs at least {MIN_VIEWS} images of the target, "
                    f"got {len(uploads)}"
                )
    job = jobs.submit(camera_id, options, kind, uploads, inputs_from=inputs_from)
    return CalibrationAccepted(calibration_id=job.id, status=QUEUED)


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
def retry_calibration(calibration_id: CalibrationPath, jobs: JobsDep) -> CalibrationAccepted:
    """Queue a failed or cancelled calibration again, from its stored inputs."""
    job = jobs.retry(calibration_id)
    return CalibrationAccepted(calibration_id=job.id, status=QUEUED)


@router.post(
    "/calibrations/{calibration_id}/cancel",
    responses={**ERRORS, 409: {"model": ErrorBody}},
)
def cancel_calibration(calibration_id: CalibrationPath, jobs: JobsDep) -> CalibrationPublic:
    """Cancel a queued or running calibration; its worker is stopped (on whichever server
    runs it) within ``UNDISTORT_JOB_POLL_SECONDS``, and nothing of it is stored."""
    return public(jobs.cancel(calibration_id))
