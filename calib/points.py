"""OpenCV-shaped point functions: ``project_points`` and ``undistort_points``.

They take an :class:`~calib.camera.Intrinsics` and a lens model where OpenCV
takes ``cameraMatrix`` and ``distCoeffs``; shapes follow OpenCV's (``(N, 3)``
or ``(N, 1, 3)`` in, the same leading shape out).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike

from calib.camera import FloatArray, Intrinsics, as_points
from calib.errors import ShapeError
from calib.models.base import LensModel


def rotation_matrix(rvec: ArrayLike) -> FloatArray:
    """A 3x3 rotation from a Rodrigues vector ``(3,)``/``(3, 1)`` or a 3x3 matrix."""
    arr = np.asarray(rvec, dtype=np.float64)
    if arr.shape == (3, 3):
        return arr
    if arr.size != 3:
        raise ShapeError(
            f"rvec must be a Rodrigues 3-vector or a 3x3 matrix, got shape {arr.shape}"
        )
    R, _ = cv2.Rodrigues(arr.reshape(3, 1))
    return np.asarray(R, dtype=np.float64)


def project_points(
    object_points: ArrayLike,
    rvec: ArrayLike,
    tvec: ArrayLike,
    intrinsics: Intrinsics,
    model: LensModel,
) -> FloatArray:
    """Project 3-D points to distorted pixels, like ``cv2.projectPoints``.

    Args:
        object_points: world points ``(..., 3)``.
        rvec: rotation camera-from-world (Rodrigues vector or 3x3 matrix).
        tvec: translation ``(3,)``; ``X_cam = R X_world + t``.
        intrinsics: the camera matrix A.
        model: the lens model.

    Returns:
        Pixels ``(..., 2)``. Unlike OpenCV no Jacobian is returned (use
        ``model.jacobian`` for the distortion part).

    Example:
        >>> from calib.models import make_model
        >>> K = Intrinsics(1000.0, 0.0, 1000.0, 960.0, 540.0)
        >>> project_points([[0.0, 0.0, 2.0]], [0, 0, 0], [0, 0, 0], K, make_model("r2r4")).tolist()
        [[960.0, 540.0]]
    """
    pts = as_points(object_points, "object_points", dim=3)
    R = rotation_matrix(rvec)
    t = np.asarray(tvec, dtype=np.float64).reshape(-1)
    if t.size != 3:
        raise ShapeError(f"tvec must have 3 elements, got shape {np.shape(tvec)}")
    cam = pts @ R.T + t
    xy = cam[..., :2] / cam[..., 2:3]
    return intrinsics.pixels_from_normalized(model.distort(xy))


def undistort_points(
    pixels: ArrayLike,
    intrinsics: Intrinsics,
    model: LensModel,
    R: ArrayLike | None = None,
    P: ArrayLike | None = None,
) -> FloatArray:
    """Undistort pixel points, like ``cv2.undistortPoints``.

    Args:
        pixels: distorted pixels ``(..., 2)``.
        intrinsics: the camera matrix A of the distorted image.
        model: the lens model (closed-form inverse where it has one,
            otherwise the generic iterative solver to 1e-14).
        R: optional 3x3 rectification rotation applied to the undistorted ray.
        P: optional new camera matrix (3x3 or 3x4); without it the output is
            in normalized coordinates, with it in pixels of P.

    Returns:
        ``(..., 2)`` undistorted points. Points with no pre-image inside the
        model's valid radius (or where an iterative inverse did not converge)
        are NaN; they are never folded back.
    """
    pix = as_points(pixels, "pixels")
    post: FloatArray | None = None
    if R is not None:
        post = np.asarray(R, dtype=np.float64)
        if post.shape != (3, 3):
            raise ShapeError(f"R must be 3x3, got {post.shape}")
    if P is not None:
        Pm = _new_camera_matrix(P)
        post = Pm if post is None else Pm @ post
    pre: FloatArray = np.linalg.inv(intrinsics.K)[:2].astype(np.float64)  # pixels -> normalized
    xy, _ = model.undistort_mapped(pix, pre=pre, post=post)
    return xy


def distort_points(
    points: ArrayLike,
    intrinsics: Intrinsics,
    model: LensModel,
    P: ArrayLike | None = None,
) -> FloatArray:
    """Distort ideal points into raw pixels: the inverse of :func:`undistort_points`.

    Args:
        points: undistorted points ``(..., 2)``: normalized coordinates, or
            (with ``P``) pixels of the camera matrix P.
        intrinsics: the camera matrix A of the raw (distorted) image.
        model: the lens model (forward distortion: no iteration).
        P: optional 3x3 camera matrix the input pixels belong to.

    Returns:
        Raw pixels ``(..., 2)``; NaN for points beyond the model's valid radius
        (model.md section 4), which have no trustworthy image.
    """
    pts = as_points(points, "points")
    if P is not None:
        pts = Intrinsics.from_matrix(_new_camera_matrix(P)).normalized_from_pixels(pts)
    out = intrinsics.pixels_from_normalized(model.distort(pts))
    with np.errstate(invalid="ignore"):
        beyond = ~(np.hypot(pts[..., 0], pts[..., 1]) <= model.valid_radius())
    out[beyond] = np.nan
    return out


def _new_camera_matrix(P: ArrayLike) -> FloatArray:
    """The 3x3 part of a new camera matrix or projection matrix P (OpenCV's ``P``)."""
    Pm = np.asarray(P, dtype=np.float64)
    if Pm.shape not in ((3, 3), (3, 4)):
        raise ShapeError(f"P must be 3x3 or 3x4, got {Pm.shape}")
    return Pm[:, :3]
