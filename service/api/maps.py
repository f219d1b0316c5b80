"""``GET /cameras/{id}/maps``: cv2.remap tables as an .npz or the binary maps format, with ETags."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated

from fastapi import APIRouter, Header, Query, Response
from starlette.types import Receive, Scope, Send

from calib.maps import MAX_SIDE, Direction
from service import maps_format
from service.api.etags import NOT_MODIFIED, IfNoneMatch, not_modified
from service.api.params import ERRORS, CameraPath, VersionQuery, resize_headers
from service.deps import MapsDep
from service.maps_service import MapsFormat, MapsRequest, ServedMapType

router = APIRouter(prefix="/cameras/{camera_id}", tags=["maps"])

NPZ = "application/octet-stream"
BIN = maps_format.MEDIA_TYPE
#: The frame of a map (or of points): the image size and the free scaling.
#: A width or height of the maps.
MapSideQuery = Annotated[int | None, Query(ge=1, le=MAX_SIDE, description="default: the profile's")]
AlphaQuery = Annotated[
    float | None,
    Query(ge=0.0, le=1.0, allow_inf_nan=False, description="free scaling; default: keep A"),
]
FormatQuery = Annotated[
    MapsFormat | None,
    Query(
        description=f"npz (numpy) or bin (the binary maps format, {BIN}); "
        f"default: the Accept header's choice, else npz"
    ),
]


def negotiate(fmt: MapsFormat | None, accept: str | None) -> MapsFormat:
    """``format=`` if given, else ``bin`` when ``Accept`` prefers the binary media type.

    The .npz is the default: an ``Accept`` that names neither (``*/*``, a browser's,
    ``application/json``) gets it, as before formats existed.
    """
    if fmt is not None:
        return fmt
    q = {"bin": 0.0, "npz": 0.0, "*": 0.0}
    for item in (accept or "").split(","):
        media, *params = (p.strip() for p in item.split(";"))
        weight = 1.0
        for p in params:
            name, _, value = p.partition("=")
            if name.strip().lower() == "q":
                try:
                    weight = min(
                        max(float(value), 0.0), 1.0
                    )  # NaN, inf: 0 or 1, as RFC 9110's range
                except ValueError:
                    weight = 0.0
        kind = {BIN: "bin", NPZ: "npz", "*/*": "*", "application/*": "*"}.get(media.lower())
        if kind is not None:
            q[kind] = max(q[kind], weight)
    npz = q["npz"] or q["*"]
    return "bin" if q["bin"] > 0 and q["bin"] >= npz else "npz"


class PartsResponse(Response):
    """A body sent as several buffers (the header and the tables, never copied together)."""

    def __init__(self, parts: Sequence[memoryview], media_type: str, headers: dict[str, str]):
        super().__init__(b"", media_type=media_type, headers=headers)
        self.parts = parts
        self.headers["content-length"] = str(sum(len(p) for p in parts))

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        await send(
            {"type": "http.response.start", "status": self.status_code, "headers": self.raw_headers}
        )
        for i, part in enumerate(self.parts):
            more = i < len(self.parts) - 1
            await send({"type": "http.response.body", "body": part, "more_body": more})


@router.get(
    "/maps",
    response_class=Response,
    responses={
        **ERRORS,
        200: {
            "content": {
                NPZ: {"schema": {"type": "string", "format": "binary"}},
                BIN: {"schema": {"type": "string", "format": "binary"}},
            },
            "description": f"numpy .npz with map1, map2, camera_matrix, roi ({NPZ}), or the "
            f"binary maps format ({BIN}, little-endian; docs/maps.md, 'The binary maps "
            f"format'):\n\n{maps_format.byte_table()}\n",
            "headers": {
                "X-Covered-Field": {
                    "description": "the field the profile is trusted over: how far from the "
                    "axis the calibration's corners reached beside the image corners' angle "
                    "(ASCII, one line), or 'not known'",
                    "schema": {"type": "string"},
                }
            },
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
    format: FormatQuery = None,
    accept: Annotated[str | None, Header(include_in_schema=False)] = None,
    if_none_match: IfNoneMatch = None,
) -> Response:
    """The maps of the active (or given) profile version for ``cv2.remap``.

    A size other than the profile's is the camera's image resized to it (the
    intrinsics are scaled; the lens model is unchanged); one of another aspect ratio
    is answered with a ``Warning`` header. Each representation (``format``, or
    ``Accept``) has its own ETag.
    """
    record, profile = maps.profile(camera_id, version)
    request = MapsRequest(
        width or profile.width, height or profile.height, alpha, direction, map_type
    )
    fmt = negotiate(format, accept)
    etag = maps.etag(record, request, fmt)
    headers = {
        "ETag": etag,
        "X-Profile-Version": str(record.version),
        "Cache-Control": "no-cache",
        "Vary": "Accept",
        "X-Covered-Field": profile.covered_field().sentence or "not known",
    }
    unchanged = not_modified(if_none_match, headers)
    if unchanged is not None:
        return unchanged
    cached, _ = maps.maps(record, profile, request)
    headers.update(resize_headers(profile, request.width, request.height))
    if fmt == "npz":
        return Response(cached.npz, media_type=NPZ, headers=headers)
    t = cached.tables
    assert t.map2 is not None
    return PartsResponse(maps_format.parts(cached.bin_header, t.map1, t.map2), BIN, headers)
