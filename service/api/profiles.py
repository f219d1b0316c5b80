"""``/cameras/{id}/profile``: the versioned calibration profile, its export and import."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from calib.errors import InvalidInputError
from calib.maps import MAX_SIDE
from calib.profiles import detect_format, import_profile, write_profile
from calib.profiles.approximate import (
    MAX_DEVIATION_PX,
    approximation_for,
    approximation_target,
)
from calib.profiles.formats import interchange_vector
from service.api.etags import NOT_MODIFIED, IfNoneMatch, not_modified
from service.api.params import ERRORS, CameraPath, VersionQuery, warning_headers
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
    return ProfileVersionPublic.model_validate(v, from_attributes=True)


def _version_headers(
    v: ProfileVersion, format: ProfileFormat = "json", approximated: float | None = None
) -> dict[str, str]:
    """A version's headers; each format of it (and each approximation limit) is its own
    representation with its own ETag (the JSON keeps the tag it always had)."""
    suffix = "" if format == "json" else f"-{format}"
    if approximated is not None:
        suffix += f"-approx{approximated:g}"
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
    approximate: Annotated[
        bool,
        Query(
            description="YAML of a lens OpenCV cannot express (piecewise, r1r2, "
            "piecewise-theta): the closest OpenCV model fitted over the valid image area "
            "(fisheye for a wide-angle lens); JSON of a kannala-brandt lens: the closest "
            "piecewise-theta one (closed-form inverse); as `undistort export --approximate`; "
            "its deviation is in X-Approximation-Max-Px / -RMS-Px"
        ),
    ] = False,
    max_deviation_px: Annotated[
        float, Query(gt=0, le=1000, description="refuse an approximation deviating more (px)")
    ] = MAX_DEVIATION_PX,
    if_none_match: IfNoneMatch = None,
) -> Response:
    """The profile: JSON as ``undistort calibrate --out`` writes it, or OpenCV / ROS YAML."""
    record, profile = maps.profile(camera_id, version)
    approximated = approximate and approximation_target(profile.model, format) is not None
    headers = _version_headers(record, format, max_deviation_px if approximated else None)
    # a version stored before today's import checks that fails them says so
    headers.update(warning_headers(*maps.parsed(record)[1]))
    unchanged = not_modified(if_none_match, headers)
    if unchanged is not None:
        return unchanged
    approx = approximation_for(profile, format, max_deviation_px) if approximated else None
    if approx is not None:
        profile = approx.profile
        headers["X-Approximation-Max-Px"] = f"{approx.max_deviation_px:.6g}"
        headers["X-Approximation-RMS-Px"] = f"{approx.rms_deviation_px:.6g}"
        headers["X-Approximation-Model"] = profile.model.id
    elif format == "json":
        return Response(record.document, media_type="application/json", headers=headers)
    if format == "json":
        return Response(profile.to_json(), media_type="application/json", headers=headers)
    # JSON is the stored document itself; the YAML formats are written by calib.profiles.profile
    try:
        text = write_profile(profile, format, camera_id)
    except InvalidInputError as exc:
        if interchange_vector(profile.model) is not None:
            raise
        raise UnprocessableError(
            f"{exc}, or ask for approximate=true: the closest OpenCV model (refused when it "
            f"deviates more than max_deviation_px, default {MAX_DEVIATION_PX:g} px)"
        ) from exc
    return Response(text, media_type="application/yaml", headers=headers)


@router.put(
    "",
    status_code=201,
    dependencies=[body_limit("max_document_bytes")],
    openapi_extra={"requestBody": {"required": True, **_PROFILE_BODY}},
    responses={
        **ERRORS,
        200: {
            "model": ProfileVersionPublic,
            "description": "the camera already has a version with this very profile: that "
            "version, made active (no new version)",
        },
        409: {"model": ErrorBody},
        413: {"model": ErrorBody},
    },
)
async def put_profile(
    camera_id: CameraPath,
    request: Request,
    response: Response,
    store: StoreDep,
    settings: SettingsDep,
    format: Annotated[ProfileFormat | None, Query(description="default: detected")] = None,
) -> ProfileVersionPublic:
    """Import a profile (our JSON, OpenCV or ROS YAML) as the camera's new active version.

    It is checked as every profile read from outside (422 naming what is implausible:
    size, camera, skew, lens, covariance, an out-of-range number, YAML anchors); its
    quality figures are left out, as an imported profile has no quality-gate verdict of
    this service (``warnings`` says so). The same profile imported again is not a new
    version: the answer is 200 with the version that holds it, made active (201 for a
    new version).
    """
    body = await request.body()
    if not body.strip():
        raise UnprocessableError("the request body is empty; send a profile document")
    fmt = format or detect_format(body)
    version, created = await run_in_threadpool(
        _import, store, camera_id, fmt, body, settings.max_image_pixels
    )
    if not created:
        response.status_code = 200
    return version


def _import(
    store: Store, camera_id: str, fmt: str, body: bytes, max_pixels: int
) -> tuple[ProfileVersionPublic, bool]:
    # the same checks as every reader of a profile (calib.profiles.plausible.check_profile)
    profile, warnings = import_profile(body, fmt, max_pixels, max_side=MAX_SIDE)
    version, created = store.import_profile_version(camera_id, profile.to_json())
    return version_public(version).model_copy(update={"warnings": warnings}), created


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
