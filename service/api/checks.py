"""How far a camera's profile can be trusted: uncertainty, drift checks and version diffs.

``GET /cameras/{id}/uncertainty`` (projection uncertainty over a grid),
``POST /cameras/{id}/verify`` (board images or a points file fitted with the
profile fixed; stored, counted in the metrics), ``GET /cameras/{id}/verifications``
(the stored checks), ``GET /cameras/{id}/verifications/{vid}`` (one, or the state
of its job) and ``GET /cameras/{id}/diff`` (two versions' projections compared
after the best-fitting rotation). The mathematics is in docs/conventions.md;
these routes validate, call :mod:`calib` and store.

A verification of at most ``verify_sync_max_images`` images (or views) holding at
most ``verify_sync_max_pixels`` pixels is answered at once (201). A larger one,
up to ``verify_max_images`` and the per-job bounds of a calibration, is stored and
queued as a job of the calibrations' queue (202 with a ``Location`` to poll): the
same computation, run by :func:`service.worker.run_verification`, stored alike.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Annotated, Any

from fastapi import APIRouter, File, Form, Query, Response, UploadFile
from fastapi.encoders import jsonable_encoder
from fastapi.responses import JSONResponse

from calib.calibration.results import CalibrationResult, ModelComparison, result_from_dict
from calib.camera import parse_pair
from calib.checks.diff import DEFAULT_GRID
from calib.checks.drift import DEFAULT_ALPHA
from calib.checks.uncertainty import candidate_profiles, model_error, uncertainty_grid
from calib.checks.verify import Verification, verify, verify_detections
from calib.jsonsafe import json_safe
from calib.profiles.plausible import COVARIANCE_LEFT_OUT
from calib.targets import detect_images
from service.api.params import (
    ERRORS,
    QUEUE_ERRORS,
    CameraPath,
    DictionaryForm,
    LegacyForm,
    MarkerForm,
    PatternForm,
    SquareForm,
    TargetForm,
    VerificationPath,
    VersionQuery,
    target_of_form,
)
from service.api.uploads import read_images, read_points
from service.deps import JobsDep, MapsDep, MetricsDep, SettingsDep, StoreDep
from service.diffs import version_diff
from service.errors import NotFoundError, UnprocessableError
from service.handlers import public_detail
from service.metrics import Metrics
from service.options import VerificationOptions
from service.records import (
    IMAGES,
    POINTS,
    SUCCEEDED,
    VERIFICATION,
    InputKind,
    Job,
    ProfileVersion,
    StoredVerification,
)
from service.schemas import (
    MAX_VERSION,
    DiffPublic,
    ErrorBody,
    ModelErrorPublic,
    UncertaintyPublic,
    VerificationJobPublic,
    VerificationPublic,
    progress_of,
)
from service.store import Store

router = APIRouter(prefix="/cameras/{camera_id}", tags=["checks"])

#: Largest grid side of the uncertainty and diff grids (the JSON grows with the product).
MAX_GRID_SIDE = 256
#: Most checks listed by ``GET /verifications``.
MAX_LISTED = 500
GRID_PATTERN = r"^[0-9]{1,4}x[0-9]{1,4}$"  # ASCII digits: \d is any Unicode digit
SideQuery = Annotated[int | None, Query(ge=1, le=100_000)]
GridQuery = Annotated[str, Query(pattern=GRID_PATTERN, description="COLUMNSxROWS")]
_UPLOAD_ERRORS: dict[int | str, dict[str, Any]] = {
    **ERRORS,
    202: {
        "model": VerificationJobPublic,
        "description": "too large to answer at once: queued as a job; poll the Location "
        "(GET /cameras/{id}/verifications/{vid})",
        "headers": {
            "Location": {
                "description": "the verification's URL",
                "schema": {"type": "string"},
            }
        },
    },
    413: {"model": ErrorBody, "description": "over UNDISTORT_VERIFY_MAX_IMAGES or a job bound"},
    **QUEUE_ERRORS,
}


def _grid(text: str) -> tuple[int, int]:
    columns, rows = parse_pair(text, "grid", "COLUMNSxROWS")
    if not (2 <= columns <= MAX_GRID_SIDE and 2 <= rows <= MAX_GRID_SIDE):
        raise UnprocessableError(
            f"grid {text!r}: columns and rows must be between 2 and {MAX_GRID_SIDE}"
        )
    return columns, rows


def _size(width: int | None, height: int | None) -> tuple[int, int] | None:
    if (width is None) != (height is None):
        raise UnprocessableError("give both width and height, or neither")
    return None if width is None or height is None else (width, height)


@router.get("/uncertainty", responses=ERRORS)
def get_uncertainty(
    camera_id: CameraPath,
    maps: MapsDep,
    store: StoreDep,
    width: SideQuery = None,
    height: SideQuery = None,
    grid: GridQuery = "64x36",
    version: VersionQuery = None,
) -> UncertaintyPublic:
    """Projection uncertainty at infinity (1 sigma, worst direction, px) over a grid.

    Beside it, ``model_error``: the model's own error, which the noise-only sigma does
    not include, measured by the other candidate models of the version's calibration
    (a ``model=all`` comparison); "not measured (no candidate fits)" without them.

    422 when the profile carries no covariance (imported from YAML, older than
    covariances, or one stored before the import's checks that fails them).
    """
    record, profile = maps.profile(camera_id, version)
    for warning in maps.parsed(record)[1]:
        if warning.startswith(COVARIANCE_LEFT_OUT):
            raise UnprocessableError(
                f"version {record.version} has no usable parameter covariance, so its "
                f"projection uncertainty is unknown: {warning.removeprefix(COVARIANCE_LEFT_OUT)}"
            )
    size = _size(width, height)
    result = uncertainty_grid(profile, _grid(grid), size).to_dict()
    error = model_error(profile, candidate_profiles(profile, _calibration(store, record)), size)
    return UncertaintyPublic(
        camera_id=camera_id,
        version=record.version,
        model_error=ModelErrorPublic(**error.to_dict()),
        **result,
    )


def _calibration(
    store: Store, record: ProfileVersion
) -> CalibrationResult | ModelComparison | None:
    """The full result of the calibration a version came from (None: imported, or gone)."""
    if not record.calibration_id:
        return None
    try:
        job = store.get_job(record.calibration_id)
    except NotFoundError:
        return None
    return None if job.result is None else result_from_dict(job.result)


def _public(v: StoredVerification) -> VerificationPublic:
    return VerificationPublic(
        id=v.id,
        camera_id=v.camera_id,
        profile_version=v.profile_version,
        verdict=v.verdict,
        # checks stored before the model rule were all decided by a fixed threshold
        rule=v.result.get("rule", "max_rms"),
        reason=v.result.get("reason") or "",
        rms=v.rms,
        rms_inliers=v.result.get("rms_inliers"),
        set_aside=int(v.result.get("set_aside") or 0),
        max_rms_px=v.max_rms_px,
        drift=v.result.get("drift"),
        input_kind=v.input_kind,
        worst=v.result.get("worst", {}),
        per_view_rms=v.result.get("per_view_rms", {}),
        views=v.result.get("views", []),
        created_at=v.created_at,
    )


def _answered_public(check: StoredVerification) -> VerificationJobPublic:
    """The state of a check answered at once: succeeded, without a job."""
    return VerificationJobPublic(
        id=check.id,
        camera_id=check.camera_id,
        status=SUCCEEDED,
        profile_version=check.profile_version,
        max_rms_px=check.max_rms_px,
        input_kind=check.input_kind,
        progress=None,
        error=None,
        attempts=0,
        created_at=check.created_at,
        updated_at=check.created_at,
        verification=_public(check),
    )


def _job_public(job: Job, check: StoredVerification | None) -> VerificationJobPublic:
    """A queued verification's state: its job's, and its check once stored."""
    options = VerificationOptions.from_dict(job.options)
    return VerificationJobPublic(
        id=job.id,
        camera_id=job.camera_id,
        status=job.status,
        profile_version=options.profile_version,
        max_rms_px=options.max_rms_px,
        input_kind=job.input_kind,
        progress=progress_of(job),
        error=None if job.error is None else public_detail(job.error),
        attempts=job.attempts,
        created_at=job.created_at,
        updated_at=job.updated_at,
        started_at=job.started_at,
        verification=None if check is None else _public(check),
    )


@router.post(
    "/verify", status_code=201, response_model=VerificationPublic, responses=_UPLOAD_ERRORS
)
def post_verify(
    camera_id: CameraPath,
    store: StoreDep,
    maps: MapsDep,
    settings: SettingsDep,
    metrics: MetricsDep,
    jobs: JobsDep,
    images: Annotated[
        list[UploadFile] | None,
        File(description="board images (up to UNDISTORT_VERIFY_MAX_IMAGES)"),
    ] = None,
    points: Annotated[
        list[UploadFile] | None, File(description="one points JSON file instead of images")
    ] = None,
    target: TargetForm = None,
    pattern: PatternForm = None,
    square_size: SquareForm = None,
    marker_size: MarkerForm = None,
    dictionary: DictionaryForm = None,
    legacy: LegacyForm = False,
    max_rms_px: Annotated[
        float | None,
        Form(
            gt=0,
            allow_inf_nan=False,
            description="decide by this fixed RMS threshold (px) instead of the model rule "
            "(default: the server's UNDISTORT_VERIFY_MAX_RMS_PX, unset: the model rule)",
        ),
    ] = None,
    alpha: Annotated[
        float,
        Form(gt=0, lt=0.5, description="false-alarm probability of the model rule"),
    ] = DEFAULT_ALPHA,
    version: Annotated[int | None, Form(ge=1, le=MAX_VERSION)] = None,
) -> Any:
    """Check a running camera: fit only the board poses with the profile fixed.

    The verdict (``rule: model``, the default) compares the residuals with what the
    profile's calibration predicts, its noise level and parameter uncertainty: ``fail``
    when they differ at confidence ``1 - alpha``, ``inconclusive`` when the views are too
    few or too weak to tell, else ``pass``; with the estimated change of the projection
    over the calibration's data region and the image regions that disagree
    (``drift``). With ``max_rms_px`` (``rule: max_rms``) it is ``pass`` when the RMS
    over all points is at most that.
    The check is stored with its time (``GET /cameras/{id}/verifications``).

    Up to ``UNDISTORT_VERIFY_SYNC_MAX_IMAGES`` images or views (and
    ``UNDISTORT_VERIFY_SYNC_MAX_PIXELS`` pixels) the check is answered at once
    (201), while one of the server's ``UNDISTORT_JOB_WORKERS`` slots is free (they are
    shared with the running jobs; with none free the check is queued as below). A larger one, up to ``UNDISTORT_VERIFY_MAX_IMAGES``, is stored and
    queued as a job (202, its state in the body and a ``Location`` to poll,
    ``GET /cameras/{id}/verifications/{vid}``), under the queue's bounds of the
    calibrations (429, 503 with ``Retry-After``). Everything is checked before
    anything is stored.
    """
    record, profile = maps.profile(camera_id, version)
    if (images is None) == (points is None):
        raise UnprocessableError("send either 'images' files or one 'points' file")
    threshold = settings.verify_max_rms_px if max_rms_px is None else max_rms_px
    sync_max = min(settings.verify_sync_max_images, settings.verify_max_images)
    bound = "UNDISTORT_VERIFY_MAX_IMAGES"
    input_kind: InputKind
    options = VerificationOptions(max_rms_px=threshold, alpha=alpha, profile_version=record.version)
    with jobs.inline_slot() as inline:
        if not inline:  # every worker slot of this server is busy: the check becomes a job
            sync_max = 0
        if points is not None:
            if len(points) != 1:
                raise UnprocessableError(f"send one 'points' file, got {len(points)}")
            input_kind = POINTS
            upload, parsed = read_points(
                points[0], settings, settings.verify_max_images, "verification", bound
            )
            if len(parsed.views) <= sync_max:
                result = verify(profile, list(parsed.views), parsed.image_size, threshold, alpha)
                return _store_check(store, metrics, camera_id, record.version, input_kind, result)
            uploads = [upload]
        else:
            input_kind = IMAGES
            board = target_of_form(target, pattern, square_size, marker_size, dictionary, legacy)
            uploads, decoded = read_images(
                images or [],
                settings,
                settings.verify_max_images,
                "verification",
                bound,
                keep_pixels=settings.verify_sync_max_pixels if len(images or []) <= sync_max else 0,
            )
            if decoded is not None:
                detections = detect_images(decoded, board)
                result = verify_detections(profile, detections, board, threshold, alpha)
                return _store_check(store, metrics, camera_id, record.version, input_kind, result)
            options = replace(options, target=board.to_dict())
    job = jobs.submit(camera_id, options, input_kind, uploads)
    return JSONResponse(
        jsonable_encoder(_job_public(job, None)),
        status_code=202,
        headers={"Location": f"/cameras/{camera_id}/verifications/{job.id}"},
    )


def _store_check(
    store: Store,
    metrics: Metrics,
    camera_id: str,
    version: int,
    input_kind: InputKind,
    result: Verification,
) -> VerificationPublic:
    stored = store.add_verification(camera_id, version, input_kind, json_safe(result.to_dict()))
    metrics.verifications.labels(result.verdict).inc()
    return _public(stored)


@router.get("/verifications", responses=ERRORS)
def list_verifications(
    camera_id: CameraPath,
    store: StoreDep,
    limit: Annotated[int, Query(ge=1, le=MAX_LISTED)] = 100,
) -> list[VerificationPublic]:
    """The camera's drift checks, newest first."""
    return [_public(v) for v in store.list_verifications(camera_id, limit)]


def _job_of(store: Store, camera_id: str, vid: str) -> Job | None:
    """The job of verification ``vid`` of the camera (None: it was answered at once)."""
    try:
        job = store.get_job(vid, kind=VERIFICATION)
    except NotFoundError:
        return None
    return job if job.camera_id == camera_id else None


@router.get("/verifications/{verification_id}", responses=ERRORS)
def get_verification(
    camera_id: CameraPath, verification_id: VerificationPath, store: StoreDep
) -> VerificationJobPublic:
    """One verification: its job's state while queued or running (and how it ended),
    with the check (``verification``, the body of a synchronous ``POST /verify``)
    once it succeeded. A check answered at once reads succeeded, without a job."""
    # the job before its check: the check and the job's end commit together, so a job
    # read as succeeded has its check (read the other way round, a job that ends
    # between the two reads would show succeeded without one)
    job = _job_of(store, camera_id, verification_id)
    if job is not None:
        check = (
            store.get_verification(camera_id, verification_id) if job.status == SUCCEEDED else None
        )
        return _job_public(job, check)
    check = store.get_verification(camera_id, verification_id)
    if check is not None:
        return _answered_public(check)
    raise NotFoundError(f"verification {verification_id!r} of camera {camera_id!r} not found")


def _verification_job(store: Store, camera_id: str, vid: str) -> Job:
    job = _job_of(store, camera_id, vid)
    if job is None:
        what = "was answered at once" if store.get_verification(camera_id, vid) else "not found"
        raise NotFoundError(f"verification job {vid!r} of camera {camera_id!r} {what}")
    return job


@router.post(
    "/verifications/{verification_id}/cancel",
    responses={**ERRORS, 409: {"model": ErrorBody}},
)
def cancel_verification(
    camera_id: CameraPath,
    verification_id: VerificationPath,
    store: StoreDep,
    jobs: JobsDep,
) -> VerificationJobPublic:
    """Cancel a queued or running verification job (its worker stops, nothing is stored)."""
    _verification_job(store, camera_id, verification_id)
    return _job_public(jobs.cancel(verification_id, kind=VERIFICATION), None)


@router.post(
    "/verifications/{verification_id}/retry",
    status_code=202,
    responses={**ERRORS, 409: {"model": ErrorBody}, **QUEUE_ERRORS},
)
def retry_verification(
    camera_id: CameraPath,
    verification_id: VerificationPath,
    store: StoreDep,
    jobs: JobsDep,
) -> VerificationJobPublic:
    """Queue a failed or cancelled verification job again, from its stored inputs."""
    _verification_job(store, camera_id, verification_id)
    return _job_public(jobs.retry(verification_id, kind=VERIFICATION), None)


FromQuery = Annotated[
    int | None,
    Query(alias="from", ge=1, le=MAX_VERSION, description="default: the version `to` replaced"),
]


@router.get("/diff", responses=ERRORS)
def get_diff(
    camera_id: CameraPath,
    maps: MapsDep,
    from_: FromQuery = None,
    to: VersionQuery = None,
    width: SideQuery = None,
    height: SideQuery = None,
    grid: GridQuery = f"{DEFAULT_GRID[0]}x{DEFAULT_GRID[1]}",
) -> DiffPublic:
    """How differently two versions project, after the best-fitting rotation (px).

    As ``mrcal-show-projection-diff``: median, p95 and max over the image where
    both are valid, the same over the region both calibrations' data cover, and
    the grid.
    """
    first, last, diff = version_diff(maps, camera_id, to, from_, _size(width, height), _grid(grid))
    return DiffPublic(camera_id=camera_id, from_version=first, to_version=last, **diff.to_dict())


@router.get(
    "/diff/heatmap",
    response_class=Response,
    responses={**ERRORS, 200: {"content": {"image/png": {}}, "description": "a PNG heatmap"}},
)
def get_diff_heatmap(
    camera_id: CameraPath,
    maps: MapsDep,
    from_: FromQuery = None,
    to: VersionQuery = None,
) -> Response:
    """The difference of ``GET /diff`` as a heatmap (the report's figure), PNG."""
    from calib.report.axes import heatmap_grid
    from calib.report.trust_figures import diff_png

    record, profile = maps.profile(camera_id, to)
    grid = heatmap_grid(profile.image_size)
    first, last, diff = version_diff(maps, camera_id, record.version, from_, None, grid)
    headers = {"X-Diff-Versions": f"{first}->{last}", "Cache-Control": "no-cache"}
    return Response(diff_png(diff), media_type="image/png", headers=headers)
