"""Measurement planes: ``/cameras/{id}/planes`` and what a plane gives (issue 25).

``POST /cameras/{id}/planes`` estimates a named plane from one view of a target
lying on it (an image, with the target fields of a calibration, or a one-view
points file) with the active profile fixed, and stores it (201; 200 when it
replaces the plane of that name); ``GET`` lists them or shows one (pose, RMS,
version, history of re-estimations), ``DELETE`` removes one. A plane's
``/maps`` are ``cv2.remap`` tables onto a rectangle of the plane at a scale in mm
per pixel (npz, ETag, cached as the camera's maps), its ``/points`` turn raw
pixels into plane millimetres with their 1 sigma (and back), its ``/image`` is a
raw image corrected onto the plane. Each uses the profile version the plane's
pose was estimated with (the active one unless its last re-estimation failed).
The mathematics is :mod:`calib.planes`'; the store keeps the planes in step with
the active version (:mod:`service.store.planes`).
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import cv2
import numpy as np
from fastapi import APIRouter, File, Form, Path, Query, Request, Response, UploadFile
from starlette.concurrency import run_in_threadpool

from calib.maps import INTERPOLATIONS, remap_image
from calib.planes import (
    DEFAULT_SOURCES,
    Plane,
    PlaneError,
    parse_region,
    pixels_to_plane,
    plane_to_pixels,
)
from calib.planes import mm_per_pixel as plane_scale
from calib.profiles import Profile
from calib.targets import detect_images
from calib.targets.images import decode_raw_image
from service.api.etags import NOT_MODIFIED, IfNoneMatch, not_modified
from service.api.images import (
    IMAGE_BODY,
    IMAGE_CONTENT,
    ImageFormat,
    Interpolation,
    encode_image,
    image_bytes,
)
from service.api.maps import NPZ
from service.api.params import (
    ERRORS,
    CameraPath,
    DictionaryForm,
    LegacyForm,
    MarkerForm,
    PatternForm,
    SquareForm,
    TargetForm,
    target_of_form,
)
from service.api.rules import READS_ONLY, body_limit
from service.api.uploads import read_images, read_points
from service.deps import MapsDep, SettingsDep, StoreDep
from service.errors import UnprocessableError
from service.imageinfo import check_image_pixels
from service.maps_service import MapsService, PlaneMapsRequest, ServedMapType
from service.planes import MAX_THICKNESS_MM, PLANE_NAME_PATTERN, PlaneOptions, estimate
from service.records import IMAGES, POINTS, InputKind, ProfileVersion, StoredPlane
from service.schemas import (
    ErrorBody,
    PlaneChange,
    PlanePointsRequest,
    PlanePointsResponse,
    PlanePublic,
    PlaneSummary,
)
from service.settings import Settings
from service.store import Store

router = APIRouter(prefix="/cameras/{camera_id}", tags=["planes"])

PlanePath = Annotated[
    str,
    Path(pattern=PLANE_NAME_PATTERN, description="plane name: 1-64 of A-Z a-z 0-9 . _ -"),
]
#: The coarsest scale, mm per pixel (a kilometre).
MAX_MM_PER_PIXEL = 1e6
MmPerPixelQuery = Annotated[
    float,
    Query(gt=0, le=MAX_MM_PER_PIXEL, allow_inf_nan=False, description="mm of the plane per pixel"),
]
RegionQuery = Annotated[
    str,
    Query(
        max_length=128,
        description="X0,Y0,X1,Y1: the rectangle of the plane shown, mm (X1 > X0, Y1 > Y0); "
        "the output is round((X1-X0)/s) by round((Y1-Y0)/s) pixels",
    ),
]
_PLANE_ERRORS: dict[int | str, dict[str, Any]] = {
    **ERRORS,
    409: {"model": ErrorBody, "description": "the camera has as many planes as it may"},
    413: {"model": ErrorBody},
}


def _request(
    maps: MapsService, mm_per_pixel: float, region: str, map_type: ServedMapType
) -> PlaneMapsRequest:
    """The maps asked for, their size checked (413 over the bound) before anything is read."""
    request = PlaneMapsRequest(mm_per_pixel, parse_region(region), map_type)
    request.checked_size(maps.max_map_pixels)
    return request


def _summary_fields(stored: StoredPlane, plane: Plane, active: int | None) -> dict[str, Any]:
    return {
        "camera_id": stored.camera_id,
        "name": stored.name,
        "profile_version": stored.profile_version,
        "current": stored.profile_version == active,
        "failure": stored.failure,
        "thickness": float(plane.thickness),
        "rms_px": float(plane.rms_px),
        "n_points": int(plane.n_points),
        "ambiguity": plane.ambiguity,
        "region": list(plane.extent),
        "created_at": stored.created_at,
        "updated_at": stored.updated_at,
    }


def plane_public(stored: StoredPlane, maps: MapsService, active: int | None) -> PlanePublic:
    plane = Plane.from_dict(stored.document)
    _, profile = maps.profile(stored.camera_id, stored.profile_version)
    options = PlaneOptions.from_dict(stored.options)
    return PlanePublic(
        **_summary_fields(stored, plane, active),
        rvec=np.asarray(plane.rvec, dtype=np.float64).tolist(),
        tvec=np.asarray(plane.tvec, dtype=np.float64).tolist(),
        covariance=np.asarray(plane.covariance, dtype=np.float64).tolist(),
        image_size=[int(v) for v in plane.image_size],
        mm_per_pixel=plane_scale(profile, plane),
        input_kind=options.input_kind,
        target=options.target,
        max_rms_px=options.max_rms_px,
        history=[PlaneChange(**entry) for entry in stored.history],
    )


def _view(
    profile: Profile,
    settings: Settings,
    image: UploadFile | None,
    points: UploadFile | None,
    target: dict[str, Any],
) -> tuple[np.ndarray, np.ndarray, InputKind, dict[str, Any] | None]:
    """The view's object points and pixels, where they came from and the target found."""
    if (image is None) == (points is None):
        raise UnprocessableError("send either one 'image' file or one 'points' file")
    if points is not None:
        _, parsed = read_points(points, settings, settings.max_images, "plane")
        if len(parsed.views) != 1:
            raise UnprocessableError(
                f"the points file has {len(parsed.views)} views; a plane is estimated from one view"
            )
        view, size = parsed.views[0], parsed.image_size
        found: tuple[np.ndarray, np.ndarray, InputKind, dict[str, Any] | None] = (
            view.object_points, view.image_points, POINTS, None
        )  # fmt: skip
    else:
        assert image is not None
        board = target_of_form(**target)
        uploads, decoded = read_images(
            [image], settings, 1, "plane", "one image a plane", keep_pixels=2**62
        )
        assert decoded is not None  # one image within the bounds is kept decoded
        detection = detect_images(decoded, board)[0]
        if detection.corners is None:
            raise UnprocessableError(
                f"the {board.description} target was not found in {uploads[0].name!r}: "
                f"{detection.reason}"
            )
        size = (int(detection.image_size[0]), int(detection.image_size[1]))
        found = (board.object_points_of(detection), detection.corners, IMAGES, board.to_dict())
    if tuple(size) != tuple(profile.image_size):
        raise UnprocessableError(
            f"the view is {size[0]}x{size[1]} pixels but the camera's profile is of "
            f"{profile.width}x{profile.height}: a plane is measured in the camera's own images"
        )
    return found


@router.post("/planes", status_code=201, responses={**_PLANE_ERRORS, 200: {"model": PlanePublic}})
def create_plane(
    camera_id: CameraPath,
    store: StoreDep,
    maps: MapsDep,
    settings: SettingsDep,
    response: Response,
    name: Annotated[str, Form(pattern=PLANE_NAME_PATTERN, description="1-64 of A-Z a-z 0-9 . _ -")],
    image: Annotated[
        UploadFile | None, File(description="one image of the target lying on the plane")
    ] = None,
    points: Annotated[
        UploadFile | None, File(description="a points JSON file of one view instead")
    ] = None,
    target: TargetForm = None,
    pattern: PatternForm = None,
    square_size: SquareForm = None,
    marker_size: MarkerForm = None,
    dictionary: DictionaryForm = None,
    legacy: LegacyForm = False,
    thickness: Annotated[
        float,
        Form(
            ge=0,
            le=MAX_THICKNESS_MM,
            allow_inf_nan=False,
            description="the target's thickness, mm: the plane is its face moved this far "
            "along its normal, away from the camera (a board lying on the conveyor)",
        ),
    ] = 0.0,
    max_rms_px: Annotated[
        float | None,
        Form(
            gt=0,
            allow_inf_nan=False,
            description="refuse a view whose RMS under the pose is above this, px "
            "(default: the library's)",
        ),
    ] = None,
) -> PlanePublic:
    """Estimate the plane ``name`` from one view with the active profile fixed, and store it.

    The plane's frame is the target's own: origin at its object point (0, 0), x and y
    along its axes, in the units of ``square_size`` (mm). Creates the plane (201) or
    replaces the one of that name whole (200, its history restarts). A view that gives
    no pose (too few points, a degenerate view, an RMS above the threshold) is a 422
    naming the reason; nothing is stored then.
    """
    record, profile = maps.profile(camera_id)
    fields = {
        "target": target,
        "pattern": pattern,
        "square_size": square_size,
        "marker_size": marker_size,
        "dictionary": dictionary,
        "legacy": legacy,
    }
    obj, pixels, kind, board = _view(profile, settings, image, points, fields)
    options = PlaneOptions(thickness, max_rms_px, board, kind)
    try:
        plane = estimate(profile, obj, pixels, options)
    except PlaneError as exc:
        raise UnprocessableError(f"the view gives no pose ({exc.reason}): {exc}") from exc
    stored, created = store.put_plane(
        camera_id, name, plane.to_dict(), options.to_dict(), record.version
    )
    response.status_code = 201 if created else 200
    return plane_public(stored, maps, store.get_camera(camera_id).active_version)


@router.get("/planes", responses=ERRORS)
def list_planes(camera_id: CameraPath, store: StoreDep) -> list[PlaneSummary]:
    """The camera's planes, by name."""
    active = store.get_camera(camera_id).active_version
    return [
        PlaneSummary(**_summary_fields(p, Plane.from_dict(p.document), active))
        for p in store.list_planes(camera_id)
    ]


@router.get("/planes/{name}", responses=ERRORS)
def get_plane(
    camera_id: CameraPath, name: PlanePath, store: StoreDep, maps: MapsDep
) -> PlanePublic:
    """One plane: its pose, RMS, uncertainty, the profile version it is of and its history."""
    stored = store.get_plane(camera_id, name)
    return plane_public(stored, maps, store.get_camera(camera_id).active_version)


@router.delete("/planes/{name}", status_code=204, responses=ERRORS)
def delete_plane(camera_id: CameraPath, name: PlanePath, store: StoreDep) -> Response:
    store.delete_plane(camera_id, name)
    return Response(status_code=204)


def _plane_profile(
    store: Store, maps: MapsService, camera_id: str, name: str
) -> tuple[StoredPlane, ProfileVersion, Profile]:
    """The stored plane and the profile version its pose is of."""
    stored = store.get_plane(camera_id, name)
    record, profile = maps.profile(camera_id, stored.profile_version)
    return stored, record, profile


@router.get(
    "/planes/{name}/maps",
    response_class=Response,
    responses={
        **_PLANE_ERRORS,
        200: {
            "content": {NPZ: {"schema": {"type": "string", "format": "binary"}}},
            "description": "numpy .npz with map1, map2 (for cv2.remap of a raw image), "
            "mm_per_pixel and region [X0, Y0, X1, Y1]: output pixel (c, r) shows plane point "
            "(X0 + c s, Y0 + r s); pixels whose ray misses the plane read outside the image",
        },
        **NOT_MODIFIED,
    },
)
def get_plane_maps(
    camera_id: CameraPath,
    name: PlanePath,
    store: StoreDep,
    maps: MapsDep,
    mm_per_pixel: MmPerPixelQuery,
    region: RegionQuery,
    map_type: ServedMapType = "float32",
    if_none_match: IfNoneMatch = None,
) -> Response:
    """Metric maps: tables that turn a raw image into a top view of a rectangle of the plane.

    A map over ``UNDISTORT_MAX_MAP_PIXELS`` is refused (413, naming the limit) before
    anything is built.
    """
    request = _request(maps, mm_per_pixel, region, map_type)
    stored, record, profile = _plane_profile(store, maps, camera_id, name)
    etag = maps.plane_etag(record, stored, request)
    headers = {"ETag": etag, "X-Profile-Version": str(record.version), "Cache-Control": "no-cache"}
    unchanged = not_modified(if_none_match, headers)
    if unchanged is not None:
        return unchanged
    cached, _ = maps.plane_maps(record, profile, stored, request)
    return Response(cached.npz, media_type=NPZ, headers=headers)


def _covariance_missing(maps: MapsService, record: ProfileVersion, profile: Profile) -> None:
    """422 when the profile has no covariance, so no measurement has a sigma."""
    if profile.covariance is not None:
        return
    why = next((w for w in maps.parsed(record)[1] if "covariance" in w), "")
    raise UnprocessableError(
        f"profile version {record.version} has no parameter covariance"
        + (f" ({why})" if why else " (imported, or made before covariances)")
        + ", so the uncertainty in mm is unknown: recalibrate the camera (a calibration "
        "stores one), or ask with sigma false"
    )


def _points(
    store: Store, maps: MapsService, camera_id: str, name: str, raw: bytes
) -> PlanePointsResponse:
    body = PlanePointsRequest.model_validate_json(raw)  # a ValidationError is a 422
    stored, record, profile = _plane_profile(store, maps, camera_id, name)
    if body.sigma:
        _covariance_missing(maps, record, profile)
    plane = Plane.from_dict(stored.document)
    pts = np.asarray(body.points, dtype=np.float64).reshape(-1, 2)
    sources = DEFAULT_SOURCES if body.sigma else ()
    if body.direction == "undistort":
        found = pixels_to_plane(profile, plane, pts, sources=sources)
    else:
        found = plane_to_pixels(profile, plane, pts, sources=sources)
    valid = np.asarray(found.valid, dtype=bool).reshape(-1)

    def rows(values: Any) -> list[list[float | None]]:
        a = np.asarray(values, dtype=np.float64).reshape(-1, 2)
        return [
            [float(x), float(y)] if ok and math.isfinite(x) and math.isfinite(y) else [None, None]
            for (x, y), ok in zip(a.tolist(), valid, strict=True)
        ]

    return PlanePointsResponse(
        points=rows(found.points),
        sigma=None if found.sigma is None else rows(found.sigma),
        valid=valid.tolist(),
        direction=body.direction,
        version=record.version,
        plane=name,
    )


@router.post(
    "/planes/{name}/points",
    responses=ERRORS,
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/PlanePointsRequest"}}
            },
        }
    },
    dependencies=[READS_ONLY, body_limit("max_points_bytes")],
)
async def plane_points(
    camera_id: CameraPath, name: PlanePath, request: Request, store: StoreDep, maps: MapsDep
) -> PlanePointsResponse:
    """Raw pixels to plane points in mm, each with its 1 sigma (and back, ``direction``
    distort).

    A pixel whose ray does not meet the plane in front of the camera is null, valid
    false. The sigma propagates the profile's parameter covariance and the pose's
    (``sigma`` false leaves it out; a profile without covariance has none: 422).
    """
    raw = await request.body()
    return await run_in_threadpool(_points, store, maps, camera_id, name, raw)


@router.post(
    "/planes/{name}/image",
    response_class=Response,
    dependencies=[READS_ONLY, body_limit("max_upload_bytes")],
    openapi_extra={"requestBody": IMAGE_BODY},
    responses={
        **_PLANE_ERRORS,
        200: {
            "content": IMAGE_CONTENT,
            "description": "the raw image corrected onto the plane: pixel (c, r) shows plane "
            "point (X0 + c s, Y0 + r s)",
        },
        415: {"model": ErrorBody},
    },
)
async def plane_image(
    camera_id: CameraPath,
    name: PlanePath,
    request: Request,
    store: StoreDep,
    maps: MapsDep,
    settings: SettingsDep,
    mm_per_pixel: MmPerPixelQuery,
    region: RegionQuery,
    interpolation: Interpolation = "linear",
    format: Annotated[
        ImageFormat | None, Query(description="default: jpeg for a JPEG, else png")
    ] = None,
    quality: Annotated[int, Query(ge=1, le=100, description="JPEG quality")] = 95,
) -> Response:
    """A raw image of the camera corrected onto a rectangle of the plane (a top view in mm),
    from the plane's cached metric maps (float32)."""
    maps_request = _request(maps, mm_per_pixel, region, "float32")
    data, filename = await image_bytes(request)

    def work() -> tuple[bytes, str, int]:
        stored, record, profile = _plane_profile(store, maps, camera_id, name)
        if not data:
            raise UnprocessableError("the image is empty")
        check_image_pixels(data, filename, settings.max_image_pixels)
        raw = decode_raw_image(data, filename)
        size = (raw.shape[1], raw.shape[0])
        wanted = tuple(Plane.from_dict(stored.document).image_size)
        if size != wanted:
            raise UnprocessableError(
                f"the image is {size[0]}x{size[1]} pixels, the plane's view {wanted[0]}x"
                f"{wanted[1]}: send an image of the camera at its own size"
            )
        cached, _ = maps.plane_maps(record, profile, stored, maps_request)
        out = remap_image(raw, cached.tables, INTERPOLATIONS[interpolation], cv2.BORDER_CONSTANT)
        encoded, media_type = encode_image(out, format, data, quality)
        return encoded, media_type, record.version

    encoded, media_type, version = await run_in_threadpool(work)
    return Response(encoded, media_type=media_type, headers={"X-Profile-Version": str(version)})
