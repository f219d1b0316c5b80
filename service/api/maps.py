"""``GET /cameras/{id}/maps``: cv2.remap tables as an .npz body, cached, with ETags."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from calib.maps import MAX_SIDE, Direction
from service.api.etags import NOT_MODIFIED, IfNoneMatch, not_modified
from service.api.params import ERRORS, CameraPath, VersionQuery, resize_headers
from service.deps import MapsDep
from service.maps_service import MapsRequest, ServedMapType

router = APIRouter(prefix="/cameras/{camera_id}", tags=["maps"])

NPZ = "application/octet-stream"
#: The frame of a map (or of points): the image size and the free scaling.
#: A width or height of the maps.
MapSideQuery = Annotated[int | None, Query(ge=1, le=MAX_SIDE, description="default: the profile's")]
AlphaQuery = Annotated[
    float | None,
    Query(ge=0.0, le=1.0, allow_inf_nan=False, description="free scaling; default: keep A"),
]


@router.get(
    "/maps",
    response_class=Response,
    responses={
        **ERRORS,
        200: {
            "content": {NPZ: {"schema": {"type": "string", "format": "binary"}}},
            "description": "numpy .npz with map1, map2, camera_matrix, roi",
        },
        **NOT_MODIFIED,
    },
)
def get_maps(
    camera_id: CameraPath,
    maps: MapsDep,
    width: MapSideQuery = None,
    height: MapSideQuery = None,
    alpha: AlphaQuery = None,
    direction: Direction = "undistort",
    map_type: ServedMapType = "float32",
    version: VersionQuery = None,
    if_none_match: IfNoneMatch = None,
) -> Response:
    """The maps of the active (or given) profile version for ``cv2.remap``.

    A size other than the profile's is the camera's image resized to it (the
    intrinsics are scaled; the lens model is unchanged); one of another aspect ratio
    is answered with a ``Warning`` header.
    """
    record, profile = maps.profile(camera_id, version)
    request = MapsRequest(
        width or profile.width, height or profile.height, alpha, direction, map_type
    )
    etag = maps.etag(record, request)
    headers = {"ETag": etag, "X-Profile-Version": str(record.version), "Cache-Control": "no-cache"}
    unchanged = not_modified(if_none_match, headers)
    if unchanged is not None:
        return unchanged
    cached, _ = maps.maps(record, profile, request)
    headers.update(resize_headers(profile, request.width, request.height))
    return Response(cached.npz, media_type=NPZ, headers=headers)
