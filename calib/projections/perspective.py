"""The perspective (pinhole) projection: rays on the z = 1 plane and pixels of a camera matrix.

Every lens model today distorts the normalized coordinates ``(x, y) = (X/Z, Y/Z)`` of
this projection (docs/conventions.md); projections of wide-angle lenses, which
distort the angle from the axis instead, belong beside it in :mod:`calib.projections`.
"""

from __future__ import annotations

import numpy as np

from calib.camera import FloatArray


def homogeneous(xy: FloatArray) -> FloatArray:
    """Homogeneous rays ``(..., 3)`` of points ``(..., 2)``."""
    return np.concatenate([xy, np.ones((*xy.shape[:-1], 1))], axis=-1)


def project(rays: FloatArray, M: FloatArray) -> FloatArray:
    """``M`` times rays ``(..., 3)``, dehomogenised to ``(..., 2)`` (NaN behind the camera)."""
    q = rays @ M.T
    with np.errstate(invalid="ignore", divide="ignore"):
        out = q[..., :2] / q[..., 2:]
    out[~(q[..., 2] > 0)] = np.nan
    return out
