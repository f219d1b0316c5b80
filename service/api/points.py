"""``POST /cameras/{id}/undistort-points`` and ``/distort-points``.

Undistorted pixels are in the frame of the maps: the same ``width``,
``height`` and ``alpha`` query parameters as ``GET maps`` (or an explicit
``camera_matrix`` in the body) pick the new camera matrix, by default the
profile's own, as the maps' default; the response names the matrix. The body
(up to 8 MiB) is parsed and validated in a worker thread, never on the event
loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, TypeVar

import numpy as np
from fastapi import APIRouter, Depends, Request, Response
from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool

from calib.points import distort_points, undistort_points
from service.api.maps import AlphaQuery, MapSideQuery
from service.api.params import ERRORS, CameraPath, VersionQuery, resize_headers
from service.api.rules import READS_ONLY, body_limit
from service.deps import MapsDep
from service.maps_service import MapsService
from service.schemas import DistortPointsRequest, PointsRequest, PointsResponse

router = APIRouter(prefix="/cameras/{camera_id}", tags=["points"])

Body = TypeVar("Body", PointsRequest, DistortPointsRequest)


def _body_doc(model: type[BaseModel]) -> dict[str, object]:
    schema = {"$ref": f"#/components/schemas/{model.__name__}"}
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": schema}}}}


def _response(
    points: np.ndarray, version: int, P: np.ndarray | None, size: tuple[int, int]
) -> PointsResponse:
    valid = np.isfinite(points).all(axis=-1)
    out = [
        [float(u), float(v)] if ok else [None, None]
        for (u, v), ok in zip(points.tolist(), valid, strict=True)
    ]
    return PointsResponse(
        points=out,  # type: ignore[arg-type]
        valid=valid.tolist(),
        version=version,
        camera_matrix=None if P is None else np.asarray(P, dtype=np.float64).tolist(),
        image_size=list(size),
    )


@dataclass(frozen=True)
class Frame:
    """The maps' query parameters that pick the undistorted pixels' camera matrix."""

    width: int | None
    height: int | None
    alpha: float | None


def get_frame(
    width: MapSideQuery = None, height: MapSideQuery = None, alpha: AlphaQuery = None
) -> Frame:
    return Frame(width, height, alpha)


FrameDep = Annotated[Frame, Depends(get_frame)]


def _compute(
    maps: MapsService,
    camera_id: str,
    version: int | None,
    frame: Frame,
    raw: bytes,
    model: type[Body],
    response: Response,
) -> PointsResponse:
    body = model.model_validate_json(raw)  # a ValidationError is a 422 (service.errors)
    record, profile = maps.profile(camera_id, version)
    size = (frame.width or profile.width, frame.height or profile.height)
    response.headers.update(resize_headers(profile, *size))
    K, P = maps.frame(record, profile, size, frame.alpha, body.camera_matrix)
    pts = np.asarray(body.points, dtype=np.float64).reshape(-1, 2)
    if isinstance(body, PointsRequest):
        in_pixels = body.output == "pixels"
        out = undistort_points(pts, K, profile.model, P=P if in_pixels else None)
    else:
        in_pixels = body.input == "pixels"
        out = distort_points(pts, K, profile.model, P=P if in_pixels else None)
    return _response(out, record.version, P if in_pixels else None, size)


def _points_route(path: str, model: type[Body], name: str, doc: str) -> None:
    """Register ``POST path``: a body of ``model``, answered by :func:`_compute`."""

    async def route(
        camera_id: CameraPath,
        request: Request,
        maps: MapsDep,
        frame: FrameDep,
        response: Response,
        version: VersionQuery = None,
    ) -> PointsResponse:
        raw = await request.body()
        return await run_in_threadpool(
            _compute, maps, camera_id, version, frame, raw, model, response
        )

    route.__name__ = route.__qualname__ = name
    route.__doc__ = doc
    router.post(
        path,
        responses=ERRORS,
        openapi_extra=_body_doc(model),
        dependencies=[READS_ONLY, body_limit("max_points_bytes")],
    )(route)


_points_route(
    "/undistort-points",
    PointsRequest,
    "undistort_points_route",
    """Distorted pixels to undistorted pixels (of the maps' camera matrix) or normalized.

    A point with no pre-image inside the model's valid radius is null, valid false.
    """,
)
_points_route(
    "/distort-points",
    DistortPointsRequest,
    "distort_points_route",
    """Undistorted points (pixels of the maps' camera matrix, or normalized) to distorted
    pixels. Points beyond the model's valid radius are null, valid false.
    """,
)
