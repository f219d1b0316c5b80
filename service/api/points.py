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

from calib.points import (
    distort_points,
    invalid_points_message,
    undistort_points,
    undistort_points_to_rays,
)
from calib.profiles import CoveredField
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
    points: np.ndarray,
    version: int,
    P: np.ndarray | None,
    size: tuple[int, int],
    message: str | None,
    field: CoveredField,
) -> PointsResponse:
    valid = np.isfinite(points).all(axis=-1)
    nulls = [None] * points.shape[-1]
    out = [
        [float(c) for c in row] if ok else nulls
        for row, ok in zip(points.tolist(), valid, strict=True)
    ]
    return PointsResponse(
        points=out,  # type: ignore[arg-type]
        valid=valid.tolist(),
        invalid=int((~valid).sum()),
        message=message,
        version=version,
        camera_matrix=None if P is None else np.asarray(P, dtype=np.float64).tolist(),
        image_size=list(size),
        covered=None if field.covered is None else field.covered.tolist(),
        field=field.sentence,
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
    lens = profile.model
    if isinstance(body, PointsRequest):
        in_pixels = body.output == "pixels"
        if body.output == "rays":
            out = undistort_points_to_rays(pts, K, lens)
        else:
            out = undistort_points(pts, K, lens, P=P if in_pixels else None)
        valid = np.isfinite(out).all(axis=-1)
        message = invalid_points_message(pts, K, lens, valid, rays=body.output == "rays")
        raw_pixels = pts
    else:
        in_pixels = body.input == "pixels"
        out = distort_points(pts, K, lens, P=P if in_pixels else None)
        bad = int((~np.isfinite(out).all(axis=-1)).sum())
        message = (
            f"{bad} of {len(out)} point(s) are beyond the lens's valid field: no image"
            if bad
            else None
        )
        raw_pixels = out
    field = profile.covered_field(raw_pixels, size)
    return _response(out, record.version, P if in_pixels else None, size, message, field)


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
    """Distorted pixels to undistorted pixels (of the maps' camera matrix), normalized, or rays.

    A point with no pre-image inside the model's valid field is null, valid false, counted
    in ``invalid`` and explained in ``message``; ``output: rays`` gives unit rays, also
    those at or beyond 90 degrees a wide-angle lens sees (which no pixel can hold).
    ``covered`` says which input pixels lie in the region the calibration's corners covered
    and ``field`` how far from the axis they reached.
    """,
)
_points_route(
    "/distort-points",
    DistortPointsRequest,
    "distort_points_route",
    """Undistorted points (pixels of the maps' camera matrix, or normalized) to distorted
    pixels. Points beyond the model's valid radius are null, valid false; ``covered`` says
    which output pixels lie in the region the calibration's corners covered.
    """,
)
