"""What no camera does: the checks that refuse a fit outright, before the quality gate.

A camera :func:`calib.camera.implausible_camera` calls implausible is no camera; a lens whose ``r f(r)`` folds inside
its own points or the image corners cannot be inverted there. The quality gate
(:mod:`calib.calibration.gate`) judges plausibility finely; these refuse.

An angular (wide-angle) lens is judged in the angle from the axis, where it is
defined: ``theta h(theta)`` must increase up to the points' largest angle, and
an image corner is reached when its ray (:meth:`calib.models.LensModel.undistort_rays`,
90 degrees or beyond too) lies within the lens's valid angle.
"""

from __future__ import annotations

import math

import numpy as np

from calib.camera import FloatArray, Intrinsics, implausible_camera
from calib.errors import CalibrationError
from calib.maps.region import corner_radius, image_corners
from calib.models import LensModel
from calib.projections import ANGULAR
from calib.projections.angular import RIGHT_ANGLE, angles_of_rays


def check_plausible(fx: float, fy: float, image_size: tuple[int, int], stage: str) -> None:
    """Focal lengths of a real camera (:func:`calib.camera.implausible_camera`).

    Degenerate views (boards parallel to the image plane or to each other) let
    Zhang's closed form return any camera; this is how that shows.

    Raises:
        CalibrationError: naming the focal lengths.
    """
    why = implausible_camera(fx, fy, image_size)
    if why is not None:
        raise CalibrationError(
            f"degenerate poses: {stage} gave an implausible camera ({why}); tilt the board "
            "differently between views"
        )


def folding_reason(model: LensModel, r_points: float, name: str) -> str | None:
    """Why a fit folds inside its own points, or None.

    A fold is r f(r) (theta h(theta) for an angular lens) turning over before the
    farthest point: a failed calibration.
    """
    if model.projection == ANGULAR:
        theta_points, theta_valid = math.atan(r_points), model.valid_angle()
        if theta_valid < theta_points:
            return (
                f"fit {name} is not monotonic over its points: theta h(theta) stops increasing "
                f"at {math.degrees(theta_valid):.2f} deg < {math.degrees(theta_points):.2f} deg "
                "(largest point angle from the axis)"
            )
        return None
    r_valid = model.valid_radius(r_points)
    if r_valid < r_points:
        return (
            f"fit {name} is not monotonic over its points: r f(r) stops increasing at "
            f"r = {r_valid:.4g} < {r_points:.4g} (largest point radius)"
        )
    return None


def corner_validity(
    intr: Intrinsics, model: LensModel, image_size: tuple[int, int]
) -> tuple[float, float, bool]:
    """``(r_corners, valid_radius, monotonic to the corners)`` (model.md section 4).

    For an angular lens monotonic means the corners' rays lie within
    :meth:`~calib.models.LensModel.valid_angle`; ``r_corners`` is then ``tan`` of
    their largest angle (infinite at 90 degrees or beyond), NaN when a corner has no ray.
    """
    if model.projection == ANGULAR:
        theta = corner_angle(intr, model, image_size)
        if math.isnan(theta):
            return math.nan, float(model.valid_radius()), False
        r = math.tan(theta) if theta < RIGHT_ANGLE else math.inf
        return r, float(model.valid_radius(r)), model.valid_angle() >= theta
    r_corners = corner_radius(intr, model, image_size)
    if math.isnan(r_corners):
        return math.nan, float(model.valid_radius()), False
    valid = float(model.valid_radius(r_corners))
    return r_corners, valid, valid >= r_corners


def corner_angle(intr: Intrinsics, model: LensModel, image_size: tuple[int, int]) -> float:
    """The largest angle from the axis (radians) of the image corners' rays, NaN if one has none."""
    rays, ok = model.undistort_rays(intr.normalized_from_pixels(image_corners(image_size)))
    if not ok.all():
        return math.nan
    theta, _ = angles_of_rays(rays)
    return float(np.max(theta))


def beyond_right_angle(
    intr: Intrinsics, model: LensModel, image_points: FloatArray, name: str
) -> str | None:
    """Why a fit cannot stand for corners whose rays are 90 degrees or more off the axis, or None.

    The refinement works on the corners' perspective coordinates ``X/Z``, which a point
    at or beyond 90 degrees does not have; an angular lens may still image it, and a fit
    that puts an observed corner there has been pulled in front of the camera.
    """
    if model.projection != ANGULAR:
        return None
    rays, ok = model.undistort_rays(intr.normalized_from_pixels(image_points))
    theta, _ = angles_of_rays(rays[ok])
    far = int(np.count_nonzero(theta >= RIGHT_ANGLE))
    if far == 0:
        return None
    return (
        f"fit {name}: {far} corner(s) are at or beyond 90 degrees from the optical axis "
        f"through the fitted lens (up to {math.degrees(float(theta.max())):.1f} deg); the "
        "refinement works on perspective coordinates X/Z, which such points do not have: "
        "leave out the views that reach behind the camera"
    )
