"""Verification of a running camera against its profile (a drift check).

A few new views of a planar target are fitted with the profile held fixed:
only each board's pose is solved (``cv2.solvePnP`` on the points undistorted
by the profile for a start, then ``scipy.optimize.least_squares`` through the
profile's own projection). If the camera has not changed, the residuals are at
the level of the corner noise; a knock, a refocus or a swapped lens shows as
residuals the pose cannot absorb. The verdict compares the RMS over all points
with a named threshold, ``max_rms_px``.

A pure principal-point shift is mostly absorbed by the poses (it looks like a
small rotation of the camera); what remains is the distortion centred in the
wrong place, so it is found in proportion to the lens's distortion.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
import scipy.optimize

from calib.calibration.refine import MIN_POINTS_PER_VIEW
from calib.camera import FloatArray, Intrinsics
from calib.errors import CalibrationError, InvalidInputError
from calib.points import project_points
from calib.profiles.profile import Profile
from calib.targets.base import Detection, Target
from calib.targets.views import View, views_from_detections

#: Default threshold on the RMS reprojection error of a verification, px.
DEFAULT_MAX_RMS_PX = 1.0
#: least_squares tolerances of the pose fit (relative; a pose has 6 numbers).
POSE_TOL = 1e-12

CheckOutcome = Literal["pass", "fail"]


@dataclass(frozen=True)
class ViewCheck:
    """One view fitted with the profile fixed.

    Attributes:
        name: the view's (image's) name.
        points: how many points it has.
        rms: its RMS reprojection error, px.
        worst_px: its largest point error, px.
        worst_index: the index of that point.
        rvec, tvec: the fitted pose camera-from-target.
    """

    name: str
    points: int
    rms: float
    worst_px: float
    worst_index: int
    rvec: FloatArray
    tvec: FloatArray

    def to_dict(self) -> dict[str, Any]:
        """Every field by name, the pose's arrays as lists."""
        return {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in vars(self).items()}


@dataclass(frozen=True)
class Verification:
    """The outcome of :func:`verify`.

    Attributes:
        views: per-view fits, in input order.
        rms: RMS over every point of every view, px.
        max_rms_px: the threshold the verdict used.
        verdict: ``"pass"`` when ``rms <= max_rms_px``, else ``"fail"``.
        image_size: the views' image size.
    """

    views: tuple[ViewCheck, ...]
    rms: float
    max_rms_px: float
    verdict: CheckOutcome
    image_size: tuple[int, int]

    @property
    def worst(self) -> ViewCheck:
        """The view holding the worst point."""
        return max(self.views, key=lambda v: v.worst_px)

    def to_dict(self) -> dict[str, Any]:
        worst = self.worst
        return {
            "verdict": self.verdict,
            "rms": self.rms,
            "max_rms_px": self.max_rms_px,
            "worst": {"view": worst.name, "index": worst.worst_index, "px": worst.worst_px},
            "per_view_rms": {v.name: v.rms for v in self.views},
            "image_size": list(self.image_size),
            "views": [v.to_dict() for v in self.views],
        }


def _check_threshold(max_rms_px: float) -> float:
    if (
        isinstance(max_rms_px, bool)
        or not isinstance(max_rms_px, int | float)
        or not (math.isfinite(max_rms_px) and max_rms_px > 0)
    ):
        raise InvalidInputError(f"max_rms_px must be a positive number, got {max_rms_px!r}")
    return float(max_rms_px)


def fit_pose(
    intrinsics: Intrinsics, profile: Profile, view: View
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The pose of one view with the camera fixed: ``(rvec, tvec, residuals (N, 2))``.

    Raises:
        InvalidInputError: too few points, or points that have no ray in this camera.
        CalibrationError: no pose puts the board in front of the camera.
    """
    obj = np.asarray(view.object_points, dtype=np.float64)
    img = np.asarray(view.image_points, dtype=np.float64)
    if obj.ndim != 2 or obj.shape[1] != 3 or img.shape != (len(obj), 2):
        raise InvalidInputError(
            f"view {view.name!r}: object points must be (N, 3) and image points (N, 2), "
            f"got {obj.shape} and {img.shape}"
        )
    if len(obj) < MIN_POINTS_PER_VIEW or not (np.isfinite(obj).all() and np.isfinite(img).all()):
        raise InvalidInputError(
            f"view {view.name!r} needs >= {MIN_POINTS_PER_VIEW} finite points, got {len(obj)}"
        )
    centred = obj - obj.mean(axis=0)
    spread = np.linalg.svd(centred, compute_uv=False)
    if not spread[1] > 1e-9 * spread[0]:
        raise InvalidInputError(
            f"view {view.name!r}: its object points are all one point or on one line; "
            "a pose needs target points spread over the plane"
        )
    model = profile.model
    xy, ok = model.undistort(intrinsics.normalized_from_pixels(img))
    if not ok.all():
        raise InvalidInputError(
            f"view {view.name!r}: {int((~ok).sum())} points lie beyond the profile's valid "
            "region (no ray): this is not the camera of the profile"
        )
    found, rvec, tvec = cv2.solvePnP(obj, xy.reshape(-1, 1, 2), np.eye(3), None)
    if not found:
        raise CalibrationError(f"view {view.name!r}: no initial pose (cv2.solvePnP failed)")

    def residuals(p: FloatArray) -> FloatArray:
        return (project_points(obj, p[:3], p[3:], intrinsics, model) - img).ravel()

    x0 = np.concatenate([np.ravel(rvec), np.ravel(tvec)])
    sol = scipy.optimize.least_squares(
        residuals, x0, method="lm", xtol=POSE_TOL, ftol=POSE_TOL, gtol=POSE_TOL
    )
    R = cv2.Rodrigues(sol.x[:3])[0]
    if np.any(obj @ R[2] + sol.x[5] <= 0) or not np.isfinite(sol.x).all():
        raise CalibrationError(
            f"view {view.name!r}: the fitted pose puts the board behind the camera"
        )
    return sol.x[:3].copy(), sol.x[3:].copy(), sol.fun.reshape(-1, 2)


def verify(
    profile: Profile,
    views: Sequence[View],
    image_size: tuple[int, int] | None = None,
    max_rms_px: float = DEFAULT_MAX_RMS_PX,
) -> Verification:
    """Check views of a planar target against a profile, solving only the board poses.

    Args:
        profile: the camera's profile (held fixed).
        views: one or more views (object points Z = 0, image points in raw pixels).
        image_size: their image size; default the profile's (other sizes use
            :meth:`Profile.intrinsics_for`).
        max_rms_px: the verdict's threshold on the RMS over all points.

    Returns:
        A :class:`Verification`.

    Raises:
        InvalidInputError: no views, bad points, a bad threshold.
        CalibrationError: a view whose pose cannot be fitted.

    Example:
        >>> from calib.simulate import virtual_camera
        >>> cam = virtual_camera(1)
        >>> profile = Profile(cam.intrinsics, cam.model, cam.image_size)
        >>> verify(profile, cam.views()).verdict
        'pass'
    """
    threshold = _check_threshold(max_rms_px)
    if not views:
        raise InvalidInputError("no views to verify")
    size = image_size or profile.image_size
    K = profile.intrinsics_for(int(size[0]), int(size[1]))
    checks, squares = [], []
    for view in views:
        rvec, tvec, res = fit_pose(K, profile, view)
        err = np.hypot(res[:, 0], res[:, 1])
        squares.append(err**2)
        worst = int(np.argmax(err))
        checks.append(
            ViewCheck(
                view.name,
                len(err),
                math.sqrt(float(np.mean(err**2))),
                float(err[worst]),
                worst,
                rvec,
                tvec,
            )
        )
    rms = math.sqrt(float(np.mean(np.concatenate(squares))))
    verdict: CheckOutcome = "pass" if rms <= threshold else "fail"
    return Verification(tuple(checks), rms, threshold, verdict, (int(size[0]), int(size[1])))


def verify_detections(
    profile: Profile,
    detections: Sequence[Detection],
    target: Target,
    max_rms_px: float = DEFAULT_MAX_RMS_PX,
) -> Verification:
    """:func:`verify` on the detections that found the target.

    The detections are :func:`calib.targets.views.detect_images`' (the
    calibration's detection).

    Raises:
        InvalidInputError: images of different sizes, or no image with the target found.
    """
    _check_threshold(max_rms_px)
    if not any(d.ok for d in detections):
        reasons = "; ".join(f"{d.name}: {d.reason}" for d in detections)
        raise InvalidInputError(f"the {target.kind} was found in none of the images ({reasons})")
    views, size = views_from_detections(detections, target, min_views=1)
    return verify(profile, views, size, max_rms_px)
