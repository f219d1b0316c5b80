"""Where fits start beyond Zhang's: a smaller spline fit projected, and the angular (wide-angle) start.

A ``piecewise-K`` fit also starts from a smaller fit's f(r) projected onto its own
spline space (:func:`projected_start`, docs/conventions.md "K segments").

The angular start is OpenCV's fisheye calibration or the equidistant lens.

Zhang's start (``cv2.calibrateCamera`` with ``r2r4``, :mod:`calib.calibration.calibrate`)
describes the lens in ``r = tan(theta)``, which a 160 degree field stretches without
bound: its focal length was 8-30 % long on the simulator's 140-160 degree cameras, and its
poses follow. An angular model
(``piecewise-theta``, ``kannala-brandt``) starts from the better of

* ``cv2.fisheye.calibrate`` (OpenCV's Kannala-Brandt calibration, skew fixed, its own
  start and extrinsics), and
* the equidistant lens ``r_d = theta`` with Zhang's intrinsics and poses,

judged by their RMS over every corner through the Kannala-Brandt lens they give
(a start that puts a corner behind the camera, or that OpenCV refuses, is dropped).
On the simulator's 140 and 160 degree cameras OpenCV's start wins (its RMS is the
noise level); the equidistant start alone converges there too (to the same RMS in
6-8 evaluations), so a data set OpenCV refuses still has a start.

The angular models then start from the least-squares projection of that start's
``h(theta)`` onto their own parameters over the corners' angles, and ``piecewise-theta``
takes its knots' span ``theta2`` from the start: the largest angle of a corner from
the axis under the start's poses (held during the fit, unlike ``piecewise``'s r2).
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from calib.calibration.refine import N_INTRINSICS, Problem, Refinement
from calib.camera import FloatArray, Intrinsics, implausible_camera
from calib.errors import CalibrationError
from calib.models import AngularModel, LensModel, RadialModel, make_model
from calib.models.angular import KannalaBrandt
from calib.projections.angular import RIGHT_ANGLE, angles_of_rays

#: The flags of the fisheye start: OpenCV's extrinsics recomputed at every step, no skew.
FISHEYE_FLAGS = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
#: Its stopping criteria (iterations, relative change): a start, refined afterwards.
FISHEYE_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-10)
#: Radii (angles) on which a smaller fit's f(r) (a start's h(theta)) is projected
#: onto a model's parameters.
PROJECTION_SAMPLES = 256


def projected_start(problem: Refinement, source: Refinement, x: FloatArray) -> FloatArray | None:
    """The start for ``problem`` from a smaller fit (``source`` at its solution ``x``), or None.

    The start is the smaller fit's intrinsics and poses, and the least-squares
    projection of its f(r) onto ``problem``'s spline space (r2 from that fit's
    points). None when either model is not purely radial.
    """
    _, xy, _, model = source.predict(x)
    if not (
        isinstance(model, RadialModel)
        and model.purely_radial
        and issubclass(problem.cls, RadialModel)
        and problem.cls.purely_radial
    ):
        return None
    r2 = float(np.max(np.hypot(xy[:, 0], xy[:, 1])))
    options: dict[str, Any] = {**problem.options, "r2": r2} if problem.tracks_r2 else {}
    zero = problem.cls(np.zeros(problem.n_dist), **options)
    assert isinstance(zero, RadialModel)
    r = np.linspace(0.0, r2, PROJECTION_SAMPLES)
    D = zero.radial_param_jacobian(r)  # the map params -> f is affine
    params, *_ = np.linalg.lstsq(D, model.radial_function(r) - zero.radial_function(r))
    full = source.full_globals(x)
    rvecs, tvecs = source.unpack_poses(x)
    intr = Intrinsics(*full[:N_INTRINSICS])
    return problem.pack(intr, np.asarray(params, dtype=np.float64), rvecs, tvecs)


@dataclass(frozen=True)
class AngularStart:
    """The start of every angular fit of one calibration.

    Attributes:
        intrinsics: the camera matrix.
        lens: the Kannala-Brandt lens of the start (the equidistant one is all zeros).
        rvecs, tvecs: ``(V, 3)`` poses camera-from-board.
        theta_max: the largest angle of a corner from the axis under these poses (radians).
        rms: RMS over every corner (px).
        source: ``"cv2.fisheye.calibrate"`` or ``"equidistant"``.
    """

    intrinsics: Intrinsics
    lens: KannalaBrandt
    rvecs: FloatArray
    tvecs: FloatArray
    theta_max: float
    rms: float
    source: str


def corner_angles(data: Problem, rvecs: FloatArray, tvecs: FloatArray) -> FloatArray:
    """``(N,)`` the angle from the optical axis of every corner under the poses (radians)."""
    cam = _camera_points(data, rvecs, tvecs)
    theta, _ = angles_of_rays(cam)
    return theta


def angular_start(
    data: Problem, zhang: tuple[Intrinsics, FloatArray, FloatArray], fix: Collection[str] = ()
) -> AngularStart:
    """The better of the fisheye start and the equidistant one (module docstring).

    Args:
        data: the correspondences.
        zhang: Zhang's ``(intrinsics, rvecs, tvecs)``.
        fix: fix flags (:data:`calib.calibration.refine.FIX_NAMES`); the refinement
            holds them, the start only keeps the principal point where they put it.

    Raises:
        CalibrationError: neither start has every corner in front of the camera
            (the refinement works on the points' perspective coordinates, so corners at
            or beyond 90 degrees from the axis are not supported).
    """
    zero = make_model("kannala-brandt")
    assert isinstance(zero, KannalaBrandt)
    candidates = [_judged(data, *zhang, zero, "equidistant")]
    fisheye = _fisheye(data, fix)
    if fisheye is not None:
        candidates.append(_judged(data, *fisheye, "cv2.fisheye.calibrate"))
    usable = [c for c in candidates if c is not None]
    if not usable:
        raise CalibrationError(
            "no start for an angular lens: some corners lie at or beyond 90 degrees from the "
            "optical axis under every start (the refinement needs every corner in front of "
            "the camera)"
        )
    return min(usable, key=lambda c: c.rms)


def start_parameters(
    model_cls: type[LensModel], options: dict[str, Any], start: AngularStart
) -> FloatArray:
    """The parameters of ``model_cls`` whose ``h(theta)`` is nearest the start's (least squares).

    ``h`` is affine in every angular model's parameters, so one linear solve over
    ``[0, theta_max]`` is the projection (exact for ``kannala-brandt`` itself).
    """
    zero = model_cls(np.zeros(len(model_cls.param_names_for(**options))), **options)
    if not isinstance(zero, AngularModel):
        raise CalibrationError(f"model {model_cls.id!r} is not an angular model")
    theta = np.linspace(0.0, start.theta_max, PROJECTION_SAMPLES)
    D = zero.angle_param_jacobian(theta)
    target = start.lens.angle_function(theta) - zero.angle_function(theta)
    params, *_ = np.linalg.lstsq(D, target)
    return np.asarray(params, dtype=np.float64)


def span_options(
    model_cls: type[LensModel], options: dict[str, Any], start: AngularStart
) -> dict[str, Any]:
    """``options`` with ``theta2`` from the start for models whose knots span an angle."""
    if model_cls.span_option == "theta2":
        return {**options, "theta2": start.theta_max}
    return dict(options)


def _camera_points(data: Problem, rvecs: FloatArray, tvecs: FloatArray) -> FloatArray:
    R = np.array([cv2.Rodrigues(r)[0] for r in rvecs])[data.view_of_point]
    cam: FloatArray = np.einsum("nij,nj->ni", R, data.object_points) + tvecs[data.view_of_point]
    return cam


def _fisheye(
    data: Problem, fix: Collection[str]
) -> tuple[Intrinsics, FloatArray, FloatArray, KannalaBrandt] | None:
    """``cv2.fisheye.calibrate`` on every corner, or None where OpenCV gives no camera."""
    obj = [v.object_points.reshape(-1, 1, 3).astype(np.float64) for v in data.views]
    img = [v.image_points.reshape(-1, 1, 2).astype(np.float64) for v in data.views]
    flags = FISHEYE_FLAGS
    w, h = data.image_size
    K0 = np.eye(3)  # ignored without CALIB_USE_INTRINSIC_GUESS
    if "principal-point" in fix:
        flags |= cv2.fisheye.CALIB_FIX_PRINCIPAL_POINT | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
        f0 = math.hypot(w, h) / math.pi  # equidistant over a 180 degree diagonal
        K0 = np.array([[f0, 0.0, (w - 1) / 2], [0.0, f0, (h - 1) / 2], [0.0, 0.0, 1.0]])
    try:
        _, K, D, rvecs, tvecs = cv2.fisheye.calibrate(
            obj, img, data.image_size, K0, np.zeros(4), flags=flags, criteria=FISHEYE_CRITERIA
        )
    except cv2.error:  # OpenCV refuses ill-conditioned data: the equidistant start remains
        return None
    K = np.asarray(K, dtype=np.float64)
    rv = np.asarray(rvecs, dtype=np.float64).reshape(-1, 3)
    tv = np.asarray(tvecs, dtype=np.float64).reshape(-1, 3)
    D = np.asarray(D, dtype=np.float64).ravel()
    if not (np.isfinite(K).all() and np.isfinite(D).all() and np.isfinite(rv).all()):
        return None
    if not np.isfinite(tv).all() or implausible_camera(K[0, 0], K[1, 1], data.image_size):
        return None
    lens = make_model("kannala-brandt", D)
    assert isinstance(lens, KannalaBrandt)
    return Intrinsics.from_matrix(K), rv, tv, lens


def _judged(
    data: Problem,
    intrinsics: Intrinsics,
    rvecs: FloatArray,
    tvecs: FloatArray,
    lens: KannalaBrandt,
    source: str,
) -> AngularStart | None:
    """The start with its RMS over every corner, or None when a corner is not in front."""
    cam = _camera_points(data, rvecs, tvecs)
    theta, _ = angles_of_rays(cam)
    if not (np.isfinite(theta).all() and float(theta.max()) < RIGHT_ANGLE):
        return None
    xy_d, ok = lens.distort_rays(cam)
    if not ok.all():
        return None
    uv = intrinsics.pixels_from_normalized(xy_d)
    rms = math.sqrt(float(np.mean(np.sum((uv - data.image_points) ** 2, axis=1))))
    if not math.isfinite(rms):
        return None
    return AngularStart(intrinsics, lens, rvecs, tvecs, float(theta.max()), rms, source)
