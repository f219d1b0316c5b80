"""The perspective (pinhole) projection: rays on the z = 1 plane and pixels of a camera matrix.

The radial lens models distort the normalized coordinates ``(x, y) = (X/Z, Y/Z)`` of
this projection (docs/conventions.md); the angular projection of wide-angle lenses
(:mod:`calib.projections.angular`) distorts the angle from the axis instead.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray


def homogeneous(xy: FloatArray) -> FloatArray:
    """Homogeneous rays ``(..., 3)`` of points ``(..., 2)``."""
    return np.concatenate([xy, np.ones((*xy.shape[:-1], 1))], axis=-1)


def unit_rays(xy: FloatArray) -> FloatArray:
    """Unit rays ``(..., 3)`` through normalized points ``(..., 2)`` (NaN stays NaN)."""
    rays = homogeneous(xy)
    out: FloatArray = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    return out


def normalized_of_rays(rays: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """``(X/Z, Y/Z)`` of rays ``(..., 3)`` and the mask of rays in front of the camera (Z > 0)."""
    z = rays[..., 2]
    front = z > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        xy = rays[..., :2] / z[..., None]
    xy = np.where(front[..., None], xy, np.nan)
    return xy, front


def project(rays: FloatArray, M: FloatArray) -> FloatArray:
    """``M`` times rays ``(..., 3)``, dehomogenised to ``(..., 2)`` (NaN behind the camera)."""
    q = rays @ M.T
    with np.errstate(invalid="ignore", divide="ignore"):
        out = q[..., :2] / q[..., 2:]
    out[~(q[..., 2] > 0)] = np.nan
    return out
