"""Verification of a running camera against its profile (a drift check).

A few new views of a planar target are fitted with the profile held fixed:
only each board's pose is solved (``cv2.solvePnP`` on the points undistorted
by the profile for a start, then ``scipy.optimize.least_squares`` through the
profile's own projection). If the camera has not changed, the residuals are at
the level the profile's calibration measured; a knock, a refocus or a swapped
lens shows as residuals the pose cannot absorb.

Two decision rules (``Verification.rule``): ``model`` (the default for a profile
with a covariance) compares the residuals with what the profile's own
calibration predicts, its noise level and parameter uncertainty, by the test of
:mod:`calib.checks.drift` (pass / fail / inconclusive); ``max_rms`` compares the
RMS over all points with a fixed threshold ``max_rms_px`` (asked for, or the
only rule a profile without covariance allows).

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
from numpy.typing import NDArray

from calib.calibration.outliers import MAX_ROUNDS, flag_outliers
from calib.calibration.refine import MIN_POINTS_PER_VIEW
from calib.camera import FloatArray, Intrinsics, resized_pixels
from calib.checks.drift import DEFAULT_ALPHA, DriftTest, FittedView, drift_test
from calib.errors import CalibrationError, InvalidInputError
from calib.points import project_points
from calib.profiles.profile import Profile
from calib.targets.base import Detection, Target
from calib.targets.views import View, views_from_detections

#: Threshold of the ``max_rms`` rule when a profile without covariance leaves no other, px.
DEFAULT_MAX_RMS_PX = 1.0
#: least_squares tolerances of the pose fit (relative; a pose has 6 numbers).
POSE_TOL = 1e-12

CheckOutcome = Literal["pass", "fail", "inconclusive"]
Rule = Literal["model", "max_rms"]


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
        set_aside: how many of its corners the outlier rule set aside.
    """

    name: str
    points: int
    rms: float
    worst_px: float
    worst_index: int
    rvec: FloatArray
    tvec: FloatArray
    set_aside: int = 0

    def to_dict(self) -> dict[str, Any]:
        """Every field by name, the pose's arrays as lists."""
        return {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in vars(self).items()}


@dataclass(frozen=True)
class Verification:
    """The outcome of :func:`verify`.

    Attributes:
        views: per-view fits, in input order.
        rms: RMS over every point of every view, px.
        max_rms_px: the threshold of the ``max_rms`` rule (None under ``model``).
        verdict: ``pass``, ``fail`` or (``model`` rule only) ``inconclusive``.
        image_size: the views' image size.
        rule: the decision rule the verdict used, ``model`` or ``max_rms``.
        reason: the verdict in words.
        rms_inliers: RMS over the corners the outlier rule kept, px.
        drift: the model rule's statistics (None when the profile has no covariance).
    """

    views: tuple[ViewCheck, ...]
    rms: float
    max_rms_px: float | None
    verdict: CheckOutcome
    image_size: tuple[int, int]
    rule: Rule = "max_rms"
    reason: str = ""
    rms_inliers: float = math.nan
    drift: DriftTest | None = None

    @property
    def worst(self) -> ViewCheck:
        """The view holding the worst point."""
        return max(self.views, key=lambda v: v.worst_px)

    def to_dict(self) -> dict[str, Any]:
        worst = self.worst
        return {
            "verdict": self.verdict,
            "rule": self.rule,
            "reason": self.reason,
            "rms": self.rms,
            "rms_inliers": self.rms_inliers,
            "set_aside": sum(v.set_aside for v in self.views),
            "max_rms_px": self.max_rms_px,
            "drift": None if self.drift is None else self.drift.to_dict(),
            "worst": {"view": worst.name, "index": worst.worst_index, "px": worst.worst_px},
            "per_view_rms": {v.name: v.rms for v in self.views},
            "image_size": list(self.image_size),
            "views": [v.to_dict() for v in self.views],
        }


def _check_threshold(max_rms_px: float | None) -> float | None:
    if max_rms_px is None:
        return None
    if (
        isinstance(max_rms_px, bool)
        or not isinstance(max_rms_px, int | float)
        or not (math.isfinite(max_rms_px) and max_rms_px > 0)
    ):
        raise InvalidInputError(f"max_rms_px must be a positive number, got {max_rms_px!r}")
    return float(max_rms_px)


def _check_alpha(alpha: float) -> float:
    if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not 0 < alpha < 0.5:
        raise InvalidInputError(f"alpha must be a probability in (0, 0.5), got {alpha!r}")
    return float(alpha)


@dataclass(frozen=True)
class PoseFit:
    """One view's pose with the camera fixed.

    Attributes:
        rvec, tvec: camera-from-target.
        residuals: ``(N, 2)`` observed minus predicted, px.
        jacobian: ``(2N, 6)`` of the predicted pixels by ``(rvec, tvec)``.
        xy: ``(N, 2)`` the points' undistorted normalized coordinates at the pose.
    """

    rvec: FloatArray
    tvec: FloatArray
    residuals: FloatArray
    jacobian: FloatArray
    xy: FloatArray


def fit_pose(intrinsics: Intrinsics, profile: Profile, view: View) -> PoseFit:
    """The pose of one view with the camera fixed.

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
    cam = obj @ R.T + sol.x[3:]
    if np.any(cam[:, 2] <= 0) or not np.isfinite(sol.x).all():
        raise CalibrationError(
            f"view {view.name!r}: the fitted pose puts the board behind the camera"
        )
    return PoseFit(
        sol.x[:3].copy(),
        sol.x[3:].copy(),
        sol.fun.reshape(-1, 2),
        np.asarray(sol.jac, dtype=np.float64),
        cam[:, :2] / cam[:, 2:],
    )


def verify(
    profile: Profile,
    views: Sequence[View],
    image_size: tuple[int, int] | None = None,
    max_rms_px: float | None = None,
    alpha: float = DEFAULT_ALPHA,
) -> Verification:
    """Check views of a planar target against a profile, solving only the board poses.

    Args:
        profile: the camera's profile (held fixed).
        views: one or more views (object points Z = 0, image points in raw pixels).
        image_size: their image size; default the profile's (other sizes use
            :meth:`Profile.intrinsics_for`).
        max_rms_px: decide by this fixed threshold on the RMS over all points
            (rule ``max_rms``); default the ``model`` rule, or
            :data:`DEFAULT_MAX_RMS_PX` for a profile without covariance.
        alpha: the ``model`` rule's false-alarm probability.

    Returns:
        A :class:`Verification`.

    Raises:
        InvalidInputError: no views, bad points, a bad threshold or alpha.
        CalibrationError: a view whose pose cannot be fitted.

    Example:
        >>> from calib.simulate import virtual_camera
        >>> cam = virtual_camera(1)
        >>> profile = Profile(cam.intrinsics, cam.model, cam.image_size)
        >>> verify(profile, cam.views()).verdict
        'pass'
    """
    threshold = _check_threshold(max_rms_px)
    alpha = _check_alpha(alpha)
    if not views:
        raise InvalidInputError("no views to verify")
    size = (int((image_size or profile.image_size)[0]), int((image_size or profile.image_size)[1]))
    K = profile.intrinsics_for(*size)
    scale = np.array([size[0] / profile.width, size[1] / profile.height])
    # RMS, worst corners and poses as OpenCV's own pose fit gives them (every corner);
    # the model rule's statistics from the fits on the corners the outlier rule keeps
    plain = [fit_pose(K, profile, view) for view in views]
    fitted = _robust_fits(K, profile, views, scale, plain)
    checks = []
    for view, fit, native in zip(views, plain, fitted, strict=True):
        err = np.hypot(fit.residuals[:, 0], fit.residuals[:, 1])
        worst = int(np.argmax(err))
        rms_view = math.sqrt(float(np.mean(err**2)))
        aside = int((~native.inlier).sum())
        checks.append(
            ViewCheck(
                view.name, len(err), rms_view, float(err[worst]), worst, fit.rvec, fit.tvec, aside
            )
        )
    all_res = np.concatenate([f.residuals for f in plain])
    kept_res = np.concatenate([f.residuals[f.inlier] for f in fitted]) * scale
    rms = math.sqrt(float(np.mean(np.sum(all_res**2, axis=1))))
    rms_in = math.sqrt(float(np.mean(np.sum(kept_res**2, axis=1))))
    drift = drift_test(profile, fitted, alpha) if profile.covariance is not None else None
    if threshold is None and drift is not None:
        verdict: CheckOutcome = drift.verdict
        return Verification(
            tuple(checks), rms, None, verdict, size, "model", drift.reason, rms_in, drift
        )
    limit = DEFAULT_MAX_RMS_PX if threshold is None else threshold
    verdict = "pass" if rms <= limit else "fail"
    why = "asked for" if threshold is not None else "the profile has no covariance, so no model"
    reason = f"RMS {rms:.3g} px {'<=' if verdict == 'pass' else '>'} {limit:g} px ({why})"
    return Verification(tuple(checks), rms, limit, verdict, size, "max_rms", reason, rms_in, drift)


def _robust_fits(
    K: Intrinsics,
    profile: Profile,
    views: Sequence[View],
    scale: FloatArray,
    first: Sequence[PoseFit],
) -> list[FittedView]:
    """Fit, set aside, refit: the calibration's outlier rule, with the poses its inliers'.

    As the calibration (:mod:`calib.calibration.outliers`): the rule is applied
    to every corner after each refit until the set no longer changes.
    """
    fits = list(first)
    fitted = _native(profile, views, fits, scale)
    for _ in range(MAX_ROUNDS):
        refit = [
            fit_pose(K, profile, _subset(v, f.inlier)) if not f.inlier.all() else None
            for v, f in zip(views, fitted, strict=True)
        ]
        fits = [
            fit if new is None else _with_all(K, profile, view, new)
            for view, fit, new in zip(views, fits, refit, strict=True)
        ]
        again = _native(profile, views, fits, scale)
        same = all(np.array_equal(a.inlier, b.inlier) for a, b in zip(again, fitted, strict=True))
        fitted = again
        if same:
            break
    return fitted


def _subset(view: View, keep: NDArray[np.bool_]) -> View:
    return View(view.name, view.object_points[keep], view.image_points[keep])


def _with_all(K: Intrinsics, profile: Profile, view: View, fit: PoseFit) -> PoseFit:
    """A pose fitted on some corners, with the residuals and Jacobian of all of them."""
    obj = np.asarray(view.object_points, dtype=np.float64)
    img = np.asarray(view.image_points, dtype=np.float64)
    x = np.concatenate([fit.rvec, fit.tvec])

    def predicted(p: FloatArray) -> FloatArray:
        return project_points(obj, p[:3], p[3:], K, profile.model).ravel()

    base = predicted(x)
    steps = 1e-7 * np.maximum(np.abs(x), 1.0)
    jac = np.stack(
        [(predicted(x + np.eye(6)[i] * steps[i]) - base) / steps[i] for i in range(6)], 1
    )
    R = cv2.Rodrigues(x[:3])[0]
    cam = obj @ R.T + x[3:]
    return PoseFit(
        fit.rvec, fit.tvec, (base - img.ravel()).reshape(-1, 2), jac, cam[:, :2] / cam[:, 2:]
    )


def _native(
    profile: Profile,
    views: Sequence[View],
    fits: Sequence[PoseFit],
    scale: FloatArray,
) -> list[FittedView]:
    """The fits in the profile's pixels, with the calibration's outlier rule applied."""
    residuals = [f.residuals / scale for f in fits]
    starts = np.cumsum([0, *(len(r) for r in residuals)])
    objects = np.concatenate([np.asarray(v.object_points, dtype=np.float64) for v in views])
    inlier = ~flag_outliers(
        np.concatenate(residuals), starts, min_points_per_view=6, object_points=objects
    )
    return [
        FittedView(
            resized_pixels(np.asarray(v.image_points, dtype=np.float64), tuple(1.0 / scale)),
            r,
            f.xy,
            (f.jacobian.reshape(-1, 2, 6) / scale[None, :, None]).reshape(-1, 6),
            inlier[starts[i] : starts[i + 1]],
        )
        for i, (v, f, r) in enumerate(zip(views, fits, residuals, strict=True))
    ]


def verify_detections(
    profile: Profile,
    detections: Sequence[Detection],
    target: Target,
    max_rms_px: float | None = None,
    alpha: float = DEFAULT_ALPHA,
) -> Verification:
    """:func:`verify` on the detections that found the target.

    The detections are :func:`calib.targets.views.detect_images`' (the
    calibration's detection).

    Raises:
        InvalidInputError: images of different sizes, or no image with the target found.
    """
    _check_threshold(max_rms_px)
    _check_alpha(alpha)
    if not any(d.ok for d in detections):
        reasons = "; ".join(f"{d.name}: {d.reason}" for d in detections)
        raise InvalidInputError(f"the {target.kind} was found in none of the images ({reasons})")
    views, size = views_from_detections(detections, target, min_views=1)
    return verify(profile, views, size, max_rms_px, alpha)
