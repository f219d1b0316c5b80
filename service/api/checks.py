"""How far a camera's profile can be trusted: uncertainty, drift checks and version diffs.

``GET /cameras/{id}/uncertainty`` (projection uncertainty over a grid),
``POST /cameras/{id}/verify`` (board images or a points file fitted with the
profile fixed; stored, counted in the metrics), ``GET /cameras/{id}/verifications``
(the stored checks) and ``GET /cameras/{id}/diff`` (two versions' projections
compared after the best-fitting rotation). The mathematics is in
docs/conventions.md; these routes validate, call :mod:`calib` and store.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, File, Form, Query, Response, UploadFile

from calib.calibrate import detect_images
from calib.detect import Target, decode_image
from calib.diff import DEFAULT_GRID, ProjectionDiff, projection_diff
from calib.pointsfile import parse_points
from calib.profile import Profile
from calib.uncertainty import uncertainty_grid
from calib.verify import Verification, verify, verify_detections
from service.api.calibrations import (
    DictionaryForm,
    LegacyForm,
    MarkerForm,
    PatternForm,
    SquareForm,
    TargetForm,
    target_of_form,
)
from service.api.cameras import ERRORS, CameraPath
from service.deps import MapsDep, MetricsDep, SettingsDep, StoreDep
from service.errors import NotFoundError, TooLargeError, UnprocessableError
from service.imageinfo import check_image_pixels
from service.maps_service import MapsService
from service.schemas import (
    MAX_VERSION,
    DiffPublic,
    ErrorBody,
    UncertaintyPublic,
    VerificationPublic,
)
from service.store import Verification as StoredVerification

router = APIRouter(prefix="/cameras/{camera_id}", tags=["checks"])

#: Largest grid side of the uncertainty and diff grids (the JSON grows with the product).
MAX_GRID_SIDE = 256
#: Most checks listed by ``GET /verifications``.
MAX_LISTED = 500
GRID_PATTERN = r"^\d{1,4}x\d{1,4}$"
VersionQuery = Annotated[
    int | None,
    Query(ge=1, le=MAX_VERSION, description="profile version (default: the active one)"),
]
SideQuery = Annotated[int | None, Query(ge=1, le=100_000)]
_UPLOAD_ERRORS = {**ERRORS, 413: {"model": ErrorBody}}


def _grid(text: str) -> tuple[int, int]:
    columns, rows = (int(v) for v in text.split("x"))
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
    width: SideQuery = None,
    height: SideQuery = None,
    grid: Annotated[str, Query(pattern=GRID_PATTERN, description="COLUMNSxROWS")] = "64x36",
    version: VersionQuery = None,
) -> UncertaintyPublic:
    """Projection uncertainty at infinity (1 sigma, worst direction, px) over a grid.

    422 when the profile carries no covariance (imported, or older than covariances).
    """
    record, profile = maps.profile(camera_id, version)
    result = uncertainty_grid(profile, _grid(grid), _size(width, height)).to_dict()
    return UncertaintyPublic(camera_id=camera_id, version=record.version, **result)


def _public(v: StoredVerification) -> VerificationPublic:
    return VerificationPublic(
        id=v.id,
        camera_id=v.camera_id,
        profile_version=v.profile_version,
        verdict=v.verdict,  # type: ignore[arg-type]
        rms=v.rms,
        max_rms_px=v.max_rms_px,
        input_kind=v.input_kind,  # type: ignore[arg-type]
        worst=v.result.get("worst", {}),
        per_view_rms=v.result.get("per_view_rms", {}),
        views=v.result.get("views", []),
        created_at=v.created_at,
    )


def _verify_images(
    profile: Profile,
    files: list[UploadFile],
    board: Target,
    threshold: float,
    max_images: int,
    max_pixels: int,
) -> Verification:
    if len(files) > max_images:
        raise TooLargeError(
            f"{len(files)} images is over the limit of {max_images} per verification"
        )
    images = []
    for i, f in enumerate(files):
        name = (f.filename or f"image{i}")[:255]
        data = f.file.read()
        if not data:
            raise UnprocessableError(f"image {name!r} is empty")
        check_image_pixels(data, name, max_pixels)
        images.append((name, decode_image(data, name)))
    detections = detect_images(images, board)
    return verify_detections(profile, detections, board, threshold)


@router.post("/verify", status_code=201, responses=_UPLOAD_ERRORS)
def post_verify(
    camera_id: CameraPath,
    store: StoreDep,
    maps: MapsDep,
    settings: SettingsDep,
    metrics: MetricsDep,
    images: Annotated[list[UploadFile] | None, File(description="1-5 board images")] = None,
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
        Form(gt=0, allow_inf_nan=False, description="threshold (default: the server's setting)"),
    ] = None,
    version: Annotated[int | None, Form(ge=1, le=MAX_VERSION)] = None,
) -> VerificationPublic:
    """Check a running camera: fit only the board poses with the profile fixed.

    The verdict is ``pass`` when the RMS over all points is at most ``max_rms_px``.
    The check is stored with its time (``GET /cameras/{id}/verifications``).
    """
    record, profile = maps.profile(camera_id, version)
    if (images is None) == (points is None):
        raise UnprocessableError("send either 'images' files or one 'points' file")
    threshold = settings.verify_max_rms_px if max_rms_px is None else max_rms_px
    kind: Literal["images", "points"]
    if points is not None:
        if len(points) != 1:
            raise UnprocessableError(f"send one 'points' file, got {len(points)}")
        kind = "points"
        upload = points[0]
        parsed = parse_points(upload.file.read(), (upload.filename or "points.json")[:255])
        if len(parsed.views) > settings.verify_max_images:
            raise TooLargeError(
                f"{len(parsed.views)} views is over the limit of {settings.verify_max_images} "
                "per verification"
            )
        result = verify(profile, list(parsed.views), parsed.image_size, threshold)
    else:
        kind = "images"
        result = _verify_images(
            profile,
            images or [],
            target_of_form(target, pattern, square_size, marker_size, dictionary, legacy),
            threshold,
            settings.verify_max_images,
            settings.max_image_pixels,
        )
    stored = store.add_verification(camera_id, record.version, kind, result.to_dict())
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


def version_diff(
    maps: MapsService,
    camera_id: str,
    to_version: int | None,
    from_version: int | None,
    size: tuple[int, int] | None = None,
    grid: tuple[int, int] = DEFAULT_GRID,
) -> tuple[int, int, ProjectionDiff]:
    """``(from, to, diff)`` of ``from_version`` (default: the one ``to_version``
    replaced) to ``to_version`` (default: the active one).

    Raises:
        NotFoundError: no such version, or no ``from`` and ``to`` replaced none.
    """
    to_record, to_profile = maps.profile(camera_id, to_version)
    if from_version is None:
        from_version = to_record.previous_version
        if from_version is None:
            raise NotFoundError(
                f"version {to_record.version} of camera {camera_id!r} replaced no version; "
                "give 'from'"
            )
    from_record, from_profile = maps.profile(camera_id, from_version)
    diff = projection_diff(from_profile, to_profile, size, grid)
    return from_record.version, to_record.version, diff


FromQuery = Annotated[
    int | None,
    Query(alias="from", ge=1, le=MAX_VERSION, description="default: the version `to` replaced"),
]
GridQuery = Annotated[str, Query(pattern=GRID_PATTERN, description="COLUMNSxROWS")]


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
    from calib.report.figures import diff_png, heatmap_grid

    record, profile = maps.profile(camera_id, to)
    grid = heatmap_grid(profile.image_size)
    first, last, diff = version_diff(maps, camera_id, record.version, from_, None, grid)
    headers = {"X-Diff-Versions": f"{first}->{last}", "Cache-Control": "no-cache"}
    return Response(diff_png(diff), media_type="image/png", headers=headers)
