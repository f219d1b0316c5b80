"""``/cameras/{id}/profile``: the versioned calibration profile, its export and import."""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from calib.profiles import Profile, detect_format, read_profile, write_profile
from service.api.etags import NOT_MODIFIED, IfNoneMatch, not_modified
from service.api.params import ERRORS, CameraPath, VersionQuery
from service.api.rules import body_limit
from service.deps import MapsDep, PageQuery, SettingsDep, StoreDep
from service.errors import UnprocessableError
from service.records import ProfileVersion
from service.schemas import ActivateRequest, ErrorBody, ProfileVersionPublic
from service.store import Store

router = APIRouter(prefix="/cameras/{camera_id}/profile", tags=["profiles"])

ProfileFormat = Literal["json", "opencv-yaml", "ros-yaml"]


_PROFILE_BODY = {
    "content": {
        "application/json": {"schema": {"type": "object", "description": "an undistort profile"}},
        "application/yaml": {"schema": {"type": "string", "description": "OpenCV or ROS YAML"}},
    }
}


def version_public(v: ProfileVersion) -> ProfileVersionPublic:
    return ProfileVersionPublic(
        version=v.version,
        active=v.active,
        source=v.source,
        calibration_id=v.calibration_id,
        sha256=v.sha256,
        created_at=v.created_at,
        previous_version=v.previous_version,
    )


def _version_headers(v: ProfileVersion, format: ProfileFormat = "json") -> dict[str, str]:
    """A version's headers; each format of it is its own representation with its own ETag
    (the JSON keeps the tag it always had)."""
    suffix = "" if format == "json" else f"-{format}"
    return {"X-Profile-Version": str(v.version), "ETag": f'"profile-{v.sha256[:32]}{suffix}"'}


@router.get(
    "",
    responses={
        **ERRORS,
        200: {
            "content": {"application/json": {}, "application/yaml": {"schema": {"type": "string"}}},
            "description": "the profile document",
        },
        **NOT_MODIFIED,
    },
)
def get_profile(
    camera_id: CameraPath,
    maps: MapsDep,
    version: VersionQuery = None,
    format: ProfileFormat = "json",
    if_none_match: IfNoneMatch = None,
) -> Response:
    """The profile: JSON as ``undistort calibrate --out`` writes it, or OpenCV / ROS YAML."""
    record, profile = maps.profile(camera_id, version)
    headers = _version_headers(record, format)
    unchanged = not_modified(if_none_match, headers)
    if unchanged is not None:
        return unchanged
    if format == "json":
        return Response(record.document, media_type="application/json", headers=headers)
    # JSON is the stored document itself; the YAML formats are written by calib.profiles.profile
    text = write_profile(profile, format, camera_id)
    return Response(text, media_type="application/yaml", headers=headers)


@router.put(
    "",
    status_code=201,
    dependencies=[body_limit("max_document_bytes")],
    openapi_extra={"requestBody": {"required": True, **_PROFILE_BODY}},
    responses={**ERRORS, 413: {"model": ErrorBody}},
)
async def put_profile(
    camera_id: CameraPath,
    request: Request,
    store: StoreDep,
    settings: SettingsDep,
    format: Annotated[ProfileFormat | None, Query(description="default: detected")] = None,
) -> ProfileVersionPublic:
    """Import a profile (our JSON, OpenCV or ROS YAML) as the camera's new active version."""
    body = await request.body()
    if not body.strip():
        raise UnprocessableError("the request body is empty; send a profile document")
    fmt = format or detect_format(body)
    return await run_in_threadpool(_import, store, camera_id, fmt, body, settings.max_image_pixels)


def _import(
    store: Store, camera_id: str, fmt: str, body: bytes, max_pixels: int
) -> ProfileVersionPublic:
    profile = read_profile(body, fmt)
    check_importable(profile, max_pixels)
    return version_public(store.add_profile_version(camera_id, profile.to_json(), "import"))


#: An imported camera's focal length, as a multiple of its larger image side.
FOCAL_RANGE = (0.01, 1000.0)
#: The largest image side a map can have (the maps route's width/height bound).
MAX_SIDE = 32767


def check_importable(profile: Profile, max_pixels: int) -> None:
    """Refuse a profile no camera of a line can have, before it becomes a version (422).

    The image size is at most ``MAX_SIDE`` a side and ``max_pixels`` in all; the
    focal lengths are within ``FOCAL_RANGE`` times the larger side; the principal
    point is within one image size of the image; and the lens model is finite and
    increasing (its valid radius) out to at least half the image diagonal.
    """
    w, h = profile.image_size
    if w > MAX_SIDE or h > MAX_SIDE or w * h > max_pixels:
        raise UnprocessableError(
            f"image_size {w}x{h} is over the limit ({MAX_SIDE} a side, {max_pixels} pixels)"
        )
    K = profile.intrinsics
    side = max(w, h)
    lo, hi = FOCAL_RANGE[0] * side, FOCAL_RANGE[1] * side
    for name, f in (("alpha", K.alpha), ("beta", K.beta)):
        if not lo <= f <= hi:
            raise UnprocessableError(
                f"intrinsic {name} = {f:g} px is implausible for a {w}x{h} image "
                f"(expected {lo:g} to {hi:g})"
            )
    if not (-w <= K.u0 <= 2 * w and -h <= K.v0 <= 2 * h):
        raise UnprocessableError(
            f"principal point ({K.u0:g}, {K.v0:g}) is far outside the {w}x{h} image"
        )
    # the normalized radius of the farthest image corner, and the model out to 3 times it
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], dtype=np.float64) - [K.u0, K.v0]
    r_corner = float(np.max(np.hypot(corners[:, 0] / K.alpha, corners[:, 1] / K.beta)))
    try:
        with np.errstate(all="ignore"):
            r_valid = float(profile.model.valid_radius(3 * r_corner))
            radii = np.linspace(0.0, r_valid, 64)
            distorted = profile.model.distort(np.stack([radii, np.zeros_like(radii)], axis=-1))
        reach = float(np.max(np.abs(distorted[:, 0]))) if np.isfinite(distorted).all() else 0.0
    except (ArithmeticError, IndexError, ValueError):  # coefficients beyond what it evaluates
        r_valid, reach = math.nan, 0.0
    if not np.isfinite(r_valid) or reach < 0.5 * r_corner:
        raise UnprocessableError(
            f"the {profile.model.id} lens model is not finite and increasing over the image "
            f"(valid to a distorted radius {reach:.3g}, the image corners are at "
            f"{r_corner:.3g} in normalized coordinates); its coefficients are implausible"
        )


@router.get("/versions", responses=ERRORS)
def list_versions(
    camera_id: CameraPath, store: StoreDep, page: PageQuery, response: Response
) -> list[ProfileVersionPublic]:
    """The camera's profile versions, oldest first, a page at a time (``Link: rel="next"``)."""
    versions = store.list_versions(camera_id, limit=page.limit, offset=page.offset)
    page.link_next(response, len(versions))
    return [version_public(v) for v in versions]


@router.post("/activate", responses={**ERRORS, 409: {"model": ErrorBody}})
def activate(camera_id: CameraPath, body: ActivateRequest, store: StoreDep) -> ProfileVersionPublic:
    """Make ``version`` the active one (roll back or forward)."""
    return version_public(store.activate(camera_id, body.version, force=body.force))
