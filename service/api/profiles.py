"""``/cameras/{id}/profile``: the versioned calibration profile, its export and import."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from calib.profile import detect_format, read_profile, write_profile
from service.api.cameras import ERRORS, CameraPath
from service.deps import MapsDep, StoreDep
from service.errors import UnprocessableError
from service.schemas import MAX_VERSION, ActivateRequest, ErrorBody, ProfileVersionPublic
from service.store import ProfileVersion, Store

router = APIRouter(prefix="/cameras/{camera_id}/profile", tags=["profiles"])

ProfileFormat = Literal["json", "opencv-yaml", "ros-yaml"]
VersionQuery = Annotated[
    int | None,
    Query(ge=1, le=MAX_VERSION, description="profile version (default: the active one)"),
]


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
        source=v.source,  # type: ignore[arg-type]
        calibration_id=v.calibration_id,
        sha256=v.sha256,
        created_at=v.created_at,
        previous_version=v.previous_version,
    )


def _version_headers(v: ProfileVersion) -> dict[str, str]:
    return {"X-Profile-Version": str(v.version), "ETag": f'"profile-{v.sha256[:32]}"'}


@router.get(
    "",
    responses={
        **ERRORS,
        200: {
            "content": {"application/json": {}, "application/yaml": {"schema": {"type": "string"}}},
            "description": "the profile document",
        },
    },
)
def get_profile(
    camera_id: CameraPath,
    maps: MapsDep,
    version: VersionQuery = None,
    format: ProfileFormat = "json",
) -> Response:
    """The profile: JSON as ``undistort calibrate --out`` writes it, or OpenCV / ROS YAML."""
    record, profile = maps.profile(camera_id, version)
    headers = _version_headers(record)
    if format == "json":
        return Response(record.document, media_type="application/json", headers=headers)
    # JSON is the stored document itself; the YAML formats are written by calib.profile
    text = write_profile(profile, format, camera_id)
    return Response(text, media_type="application/yaml", headers=headers)


@router.put(
    "",
    status_code=201,
    openapi_extra={"requestBody": {"required": True, **_PROFILE_BODY}},
    responses={**ERRORS, 413: {"model": ErrorBody}},
)
async def put_profile(
    camera_id: CameraPath,
    request: Request,
    store: StoreDep,
    format: Annotated[ProfileFormat | None, Query(description="default: detected")] = None,
) -> ProfileVersionPublic:
    """Import a profile (our JSON, OpenCV or ROS YAML) as the camera's new active version."""
    body = await request.body()
    if not body.strip():
        raise UnprocessableError("the request body is empty; send a profile document")
    fmt = format or detect_format(body)
    return await run_in_threadpool(_import, store, camera_id, fmt, body)


def _import(store: Store, camera_id: str, fmt: str, body: bytes) -> ProfileVersionPublic:
    profile = read_profile(body, fmt)
    return version_public(store.add_profile_version(camera_id, profile.to_json(), "import"))


@router.get("/versions", responses=ERRORS)
def list_versions(camera_id: CameraPath, store: StoreDep) -> list[ProfileVersionPublic]:
    return [version_public(v) for v in store.list_versions(camera_id)]


@router.post("/activate", responses={**ERRORS, 409: {"model": ErrorBody}})
def activate(camera_id: CameraPath, body: ActivateRequest, store: StoreDep) -> ProfileVersionPublic:
    """Make ``version`` the active one (roll back or forward)."""
    return version_public(store.activate(camera_id, body.version, force=body.force))
