"""OpenCV-shaped point functions: ``project_points``, ``undistort_points`` and its rays.

They take an :class:`~calib.camera.Intrinsics` and a lens model where OpenCV
takes ``cameraMatrix`` and ``distCoeffs``; shapes follow OpenCV's (``(N, 3)``
or ``(N, 1, 3)`` in, the same leading shape out).
"""

from __future__ import annotations

import math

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


def undistort_points_to_rays(
    pixels: ArrayLike,
    intrinsics: Intrinsics,
    model: LensModel,
    R: ArrayLike | None = None,
) -> FloatArray:
    """Unit camera-frame rays of distorted pixels: ``undistort_points`` for every field.

    A wide-angle (angular) lens sees rays at and beyond 90 degrees from its
    axis, which have no perspective point (:func:`undistort_points` gives NaN
    there); their rays are well defined. As ``cv2.fisheye.undistortPoints``
    followed by the normalisation of ``(x, y, 1)``, but covering the lens's
    whole valid field (``model.valid_angle()``).

    Args:
        pixels: distorted pixels ``(..., 2)``.
        intrinsics: the camera matrix A of the distorted image.
        model: the lens model.
        R: optional rectification rotation (3x3 or Rodrigues vector) applied to the rays.

    Returns:
        ``(..., 3)`` unit rays; NaN where the pixel has no valid pre-image
        (beyond the model's valid field, or where an iterative inverse did not
        converge), never folded back.

    Example:
        >>> from calib.models import make_model
        >>> K = Intrinsics(300.0, 0.0, 300.0, 320.0, 240.0)
        >>> lens = make_model("kannala-brandt", {"k1": 0.0, "k2": 0.0, "k3": 0.0, "k4": 0.0})
        >>> ray = undistort_points_to_rays([[320.0 + 300.0 * 1.8, 240.0]], K, lens)
        >>> round(math.degrees(math.acos(ray[0, 2])), 6)  # 1.8 rad from the axis: no perspective point
        103.132403
    """
    pix = as_points(pixels, "pixels")
    rays, _ = model.undistort_rays(intrinsics.normalized_from_pixels(pix))
    if R is not None:
        rays = rays @ rotation_matrix(R).T
    return rays


def invalid_points_message(
    pixels: ArrayLike, intrinsics: Intrinsics, model: LensModel, valid: ArrayLike, *, rays: bool
) -> str | None:
    """Why some undistorted points are invalid, in one sentence; None when every one is valid.

    Names the count, the lens's valid field (degrees from the axis) and, for
    points undistorted to perspective points (``rays`` False), how many of the
    invalid ones have a ray at or beyond 90 degrees (a wide-angle lens sees
    them; ask for rays).
    """
    ok = np.asarray(valid, dtype=bool)
    bad = int((~ok).sum())
    if bad == 0:
        return None
    wide = 0
    if not rays:
        ray = undistort_points_to_rays(as_points(pixels, "pixels")[~ok], intrinsics, model)
        with np.errstate(invalid="ignore"):
            wide = int((ray[..., 2] <= 0.0).sum())
    parts = []
    if wide:
        parts.append(
            f"{wide} are rays at or beyond 90 degrees from the axis, which have no "
            "perspective point (ask for rays)"
        )
    if bad > wide:
        parts.append(
            f"{bad - wide} are beyond the lens's valid field "
            f"({math.degrees(model.valid_angle()):.4g} degrees from the axis) or, for an "
            "iterative inverse, did not converge"
        )
    return f"{bad} of {ok.size} point(s) have no valid pre-image: " + "; ".join(parts)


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
