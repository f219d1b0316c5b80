"""The pose of a measurement plane from one view of a target lying on it, the profile held.

1. The view is checked: enough points (:data:`MIN_PLANE_POINTS`), not on a line, not
   crowded into a few pixels.
2. The pixels are unprojected with the profile (``Intrinsics.normalized_from_pixels``,
   then the model's ``undistort_rays``) and ``cv2.solvePnP`` (IPPE, the planar
   solver) gives a first pose from the rays with an identity camera matrix.
3. ``thickness`` moves the plane along the target's normal away from the camera:
   the view's points lie at ``z = -thickness`` (or ``+``) in the plane's frame, and
   the pose refined is the plane's own.
4. ``scipy.optimize.least_squares`` (Levenberg-Marquardt) refines the pose in pixel
   space through the profile's own projection (:mod:`calib.planes.geometry`); the
   covariance of the pose is ``sigma^2 (J^T J)^-1`` with
   ``sigma^2 = sum r^2 / (2N - 6)``, the view's own residual noise.
5. A view whose RMS is over ``max_rms_px``, or whose points end behind the camera
   or beyond the lens's valid field, gives no plane (:class:`calib.errors.PlaneError`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from calib.camera import FloatArray, as_points
from calib.errors import InvalidInputError, InvalidParameterError, PlaneError, ShapeError
from calib.planes.geometry import derivatives, project_plane
from calib.planes.plane import MAX_COORDINATE, MAX_PLANE_POINTS, MAX_THICKNESS_MM, Plane
from calib.points import rotation_matrix
from calib.profiles.profile import Profile
from calib.targets.base import Target

#: Fewest points a plane is estimated from: a pose has 6 unknowns, and the residual
#: noise (2N - 6 degrees of freedom) needs a few more.
MIN_PLANE_POINTS = 6

#: Largest reprojection RMS of a plane's view (px): the quality gate's fail level of a
#: calibration's RMS (a wrong board size or a bad detection shows well above it).
DEFAULT_PLANE_MAX_RMS = 2.0

#: Points on a line: the smaller spread of the target points over the larger below this.
MIN_SPREAD_RATIO = 0.02

#: Points crowded together: the smaller standard deviation of the pixels below this (px).
MIN_PIXEL_SPREAD = 2.0

#: Largest condition number of the pose's normal matrix (else its pose is undetermined).
MAX_CONDITION = 1e12

#: Stopping tolerances of the refinement (as the calibration's, calib.calibration.refine).
TOLERANCE = 1e-10


def estimate_plane(
    profile: Profile,
    object_points: ArrayLike,
    pixels: ArrayLike,
    *,
    thickness: float = 0.0,
    max_rms_px: float = DEFAULT_PLANE_MAX_RMS,
    target: Target | None = None,
) -> Plane:
    """Estimate the measurement plane from one view of a target lying on it.

    Args:
        profile: the camera's profile (held fixed); the pixels are of its image size.
        object_points: ``(N, 3)`` (Z = 0) or ``(N, 2)`` target points in mm.
        pixels: ``(N, 2)`` their detected raw pixels.
        thickness: mm from the target's face to the plane (>= 0), along the target's
            normal away from the camera (the conveyor under a board).
        max_rms_px: the largest reprojection RMS accepted (px).
        target: the target the points come from, when known: a symmetric one
            (:meth:`calib.targets.base.Target.turns`) is noted in ``ambiguity``.

    Returns:
        The plane: its frame is the target's (origin at object point (0, 0), x and y
        along the target's axes), moved by ``thickness``.

    Raises:
        ShapeError: arrays of the wrong shape.
        InvalidInputError: non-finite or out-of-range points, points not planar.
        InvalidParameterError: a negative or non-finite thickness or threshold.
        PlaneError: the view gives no pose; ``reason`` says why (too_few_points,
            degenerate, rms_too_high, behind_camera, outside_lens, not_converged).

    Example:
        >>> from calib.simulate import chessboard_camera
        >>> from calib.calibration.calibrate import calibrate
        >>> from calib.models import make_model
        >>> cam = chessboard_camera(make_model("r2r4", [-0.2, 0.05]))
        >>> profile = calibrate(cam.views(), cam.image_size, "r2r4").to_profile()
        >>> plane = estimate_plane(profile, cam.object_points, cam.project()[0], thickness=3.0)
        >>> bool(np.allclose(plane.rvec, cam.rvecs[0], atol=1e-6)), plane.thickness
        (True, 3.0)
    """
    obj, pix = _checked_view(object_points, pixels)
    d = _finite(thickness, "thickness", 0.0, MAX_THICKNESS_MM)
    limit = _finite(max_rms_px, "max_rms_px", 0.0, MAX_COORDINATE)
    if limit <= 0:
        raise InvalidParameterError(f"max_rms_px must be > 0, got {max_rms_px!r}")
    _check_spread(obj, pix)
    start = _initial_pose(profile, obj, pix)
    away = 1.0 if float(rotation_matrix(start[:3])[:, 2] @ start[3:]) >= 0 else -1.0
    points = obj.copy()
    points[:, 2] -= away * d  # the view's face, in the frame of the plane below it
    start[3:] += away * d * rotation_matrix(start[:3])[:, 2]
    pose = _refine(profile, points, pix, start)
    D = derivatives(profile, pose, points)
    if not D.valid.all():
        _where_invalid(profile, pose, points)
    residuals = D.pixels - pix
    n = len(pix)
    ssr = float(np.sum(residuals**2))
    rms = math.sqrt(ssr / n)
    if rms > limit:
        raise PlaneError(
            "rms_too_high",
            f"the view's reprojection RMS is {rms:.3g} px, over the limit of {limit:g} px: "
            "a bad detection, a bent target, or another camera's profile",
        )
    J = D.by_pose.reshape(2 * n, 6)
    JtJ = J.T @ J
    if not np.isfinite(JtJ).all() or np.linalg.cond(JtJ) > MAX_CONDITION:
        raise PlaneError(
            "degenerate", "the view does not determine the pose (singular normal matrix)"
        )
    covariance = ssr / (2 * n - 6) * np.linalg.inv(JtJ)
    return Plane(
        rvec=pose[:3].copy(),
        tvec=pose[3:].copy(),
        thickness=d,
        rms_px=rms,
        n_points=n,
        covariance=0.5 * (covariance + covariance.T),
        image_size=profile.image_size,
        object_points=obj,
        pixels=pix,
        ambiguity=orientation_ambiguity(target),
    )


def orientation_ambiguity(target: Target | None) -> str | None:
    """Why the plane's orientation may be ambiguous with this target, or None."""
    if target is None:
        return None
    turns = target.turns()
    if not turns:
        return None
    shown = ", ".join(f"{t} deg" for t in turns)
    return (
        f"the {target.description} target looks the same turned by {shown} in its plane, so "
        "the plane's x and y axes (and its origin) depend on how the detector ordered its "
        "points in this view; use a target that fixes them (a ChArUco board, or a chessboard "
        "with one odd and one even count of inner corners)"
    )


def refit_plane(profile: Profile, plane: Plane, max_rms_px: float = DEFAULT_PLANE_MAX_RMS) -> Plane:
    """The plane estimated again from its stored view with another profile (version).

    Raises:
        PlaneError: as :func:`estimate_plane`.
    """
    out = estimate_plane(
        profile,
        plane.object_points,
        plane.pixels,
        thickness=plane.thickness,
        max_rms_px=max_rms_px,
    )
    return replace(out, ambiguity=plane.ambiguity)


def _finite(value: object, name: str, lo: float, hi: float) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name} must be a number, got {value!r}") from exc
    if not (math.isfinite(x) and lo <= x <= hi):
        raise InvalidParameterError(
            f"{name} must be a finite number in [{lo:g}, {hi:g}], got {value!r}"
        )
    return x


def _checked_view(object_points: ArrayLike, pixels: ArrayLike) -> tuple[FloatArray, FloatArray]:
    try:
        obj = np.array(object_points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ShapeError("object_points must be an (N, 3) or (N, 2) array of numbers") from exc
    if obj.ndim != 2 or obj.shape[1] not in (2, 3):
        raise ShapeError(f"object_points must have shape (N, 3) or (N, 2), got {obj.shape}")
    if obj.shape[1] == 2:
        obj = np.concatenate([obj, np.zeros((len(obj), 1))], axis=1)
    pix = as_points(pixels, "pixels").reshape(-1, 2)
    if len(pix) != len(obj):
        raise ShapeError(f"{len(obj)} object points but {len(pix)} pixels")
    if len(obj) > MAX_PLANE_POINTS:
        raise InvalidInputError(
            f"a plane's view holds at most {MAX_PLANE_POINTS} points, got {len(obj)}"
        )
    for name, arr in (("object_points", obj), ("pixels", pix)):
        if not np.isfinite(arr).all() or np.abs(arr).max(initial=0.0) > MAX_COORDINATE:
            raise InvalidInputError(f"{name} must be finite numbers of at most {MAX_COORDINATE:g}")
    if not np.all(obj[:, 2] == 0.0):
        raise InvalidInputError("object_points must be points of a planar target (Z = 0)")
    if len(obj) < MIN_PLANE_POINTS:
        raise PlaneError(
            "too_few_points",
            f"a plane needs at least {MIN_PLANE_POINTS} points of its view, got {len(obj)}",
        )
    return np.ascontiguousarray(obj), np.ascontiguousarray(pix)


def _check_spread(obj: FloatArray, pix: FloatArray) -> None:
    """Refuse points on a line (target or image) and points crowded into a few pixels."""
    s_obj = np.linalg.svd(obj[:, :2] - obj[:, :2].mean(axis=0), compute_uv=False)
    if not s_obj[0] > 0 or s_obj[1] < MIN_SPREAD_RATIO * s_obj[0]:
        raise PlaneError(
            "degenerate",
            "the view's target points lie on a line (or one point): a line does not fix a plane",
        )
    s_pix = np.linalg.svd(pix - pix.mean(axis=0), compute_uv=False) / math.sqrt(len(pix))
    if s_pix[1] < MIN_PIXEL_SPREAD or s_pix[1] < MIN_SPREAD_RATIO * s_pix[0]:
        raise PlaneError(
            "degenerate",
            f"the view's pixels lie on a line or within a few pixels (spread {s_pix[1]:.3g} px "
            f"across, at least {MIN_PIXEL_SPREAD:g} needed): the plane is seen edge-on or too small",
        )


def _initial_pose(profile: Profile, obj: FloatArray, pix: FloatArray) -> FloatArray:
    """A first pose from the unprojected rays (cv2.solvePnP, IPPE, identity camera)."""
    rays, ok = profile.model.undistort_rays(profile.intrinsics.normalized_from_pixels(pix))
    front = ok & (rays[:, 2] > 1e-6)
    if not ok.all():
        raise PlaneError(
            "outside_lens",
            f"{int((~ok).sum())} of the view's pixels are beyond the lens's valid field: "
            "they have no ray",
        )
    if front.sum() < MIN_PLANE_POINTS:
        raise PlaneError(
            "outside_lens", "too few of the view's rays point forwards for a first pose"
        )
    xy = rays[front, :2] / rays[front, 2:3]
    found, rvec, tvec = cv2.solvePnP(
        obj[front].reshape(-1, 1, 3),
        xy.reshape(-1, 1, 2),
        np.eye(3),
        None,
        flags=cv2.SOLVEPNP_IPPE,
    )
    pose = np.concatenate([np.ravel(rvec), np.ravel(tvec)]).astype(np.float64)
    if not found or not np.isfinite(pose).all():
        raise PlaneError("degenerate", "cv2.solvePnP found no pose for the view")
    return pose


def _refine(profile: Profile, points: FloatArray, pix: FloatArray, start: FloatArray) -> FloatArray:
    K, model = profile.intrinsics, profile.model

    def residuals(p: FloatArray) -> FloatArray:
        q, _ = project_plane(K, model, p, points)
        # a point beyond the valid field during the search: far off, not NaN
        return np.nan_to_num((q - pix).ravel(), nan=1e6)

    def jacobian(p: FloatArray) -> FloatArray:
        return np.nan_to_num(derivatives(profile, p, points).by_pose.reshape(-1, 6))

    fit = least_squares(
        residuals, start, jac=jacobian, method="lm", ftol=TOLERANCE, xtol=TOLERANCE, gtol=TOLERANCE
    )
    if fit.status <= 0 or not np.isfinite(fit.x).all():
        raise PlaneError("not_converged", f"the pose refinement did not converge: {fit.message}")
    pose: FloatArray = fit.x
    return pose


def _where_invalid(profile: Profile, pose: FloatArray, points: FloatArray) -> None:
    R = rotation_matrix(pose[:3])
    cam = points @ R.T + pose[3:]
    if (cam[:, 2] <= 0).any():
        raise PlaneError(
            "behind_camera",
            f"{int((cam[:, 2] <= 0).sum())} of the view's points are behind the camera",
        )
    raise PlaneError(
        "outside_lens", "some of the view's points project beyond the lens's valid field"
    )
