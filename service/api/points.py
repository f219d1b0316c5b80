"""``POST /cameras/{id}/undistort-points`` and ``/distort-points``."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter

from calib.projection import distort_points, undistort_points
from service.api.cameras import ERRORS, CameraPath
from service.api.profiles import VersionQuery
from service.deps import MapsDep
from service.schemas import DistortPointsRequest, PointsRequest, PointsResponse

router = APIRouter(prefix="/cameras/{camera_id}", tags=["points"])


def _response(points: np.ndarray, valid: np.ndarray, version: int) -> PointsResponse:
    valid = valid & np.isfinite(points).all(axis=-1)
    out = [
        [float(u), float(v)] if ok else [None, None]
        for (u, v), ok in zip(points.tolist(), valid, strict=True)
    ]
    return PointsResponse(points=out, valid=valid.tolist(), version=version)  # type: ignore[arg-type]


@router.post("/undistort-points", responses=ERRORS)
def undistort_points_route(
    camera_id: CameraPath, body: PointsRequest, maps: MapsDep, version: VersionQuery = None
) -> PointsResponse:
    """Distorted pixels to undistorted pixels (of the same camera matrix) or normalized.

    A point with no pre-image inside the model's valid radius is null, valid false.
    """
    record, profile = maps.profile(camera_id, version)
    pixels = np.asarray(body.points, dtype=np.float64).reshape(-1, 2)
    K = profile.intrinsics
    P = K.K if body.output == "pixels" else None
    out = undistort_points(pixels, K, profile.model, P=P)
    return _response(out, np.ones(len(pixels), bool), record.version)


@router.post("/distort-points", responses=ERRORS)
def distort_points_route(
    camera_id: CameraPath, body: DistortPointsRequest, maps: MapsDep, version: VersionQuery = None
) -> PointsResponse:
    """Undistorted points (pixels of the camera matrix, or normalized) to distorted pixels.

    Points beyond the model's valid radius are null, valid false.
    """
    record, profile = maps.profile(camera_id, version)
    pts = np.asarray(body.points, dtype=np.float64).reshape(-1, 2)
    K = profile.intrinsics
    out = distort_points(pts, K, profile.model, P=K.K if body.input == "pixels" else None)
    return _response(out, np.ones(len(pts), bool), record.version)
