"""What no camera does: the checks that refuse a fit outright, before the quality gate.

A camera :func:`calib.camera.implausible_camera` calls implausible is no camera; a lens whose ``r f(r)`` folds inside
its own points or the image corners cannot be inverted there. The quality gate
(:mod:`calib.calibration.gate`) judges plausibility finely; these refuse.
"""

from __future__ import annotations

import math

from calib.camera import Intrinsics, implausible_camera
from calib.errors import CalibrationError
from calib.maps.region import corner_radius
from calib.models import LensModel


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

    A fold is r f(r) turning over before the farthest point: a failed calibration.
    """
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
    """``(r_corners, valid_radius, monotonic to the corners)`` (model.md section 4)."""
    r_corners = corner_radius(intr, model, image_size)
    if math.isnan(r_corners):
        return math.nan, float(model.valid_radius()), False
    valid = float(model.valid_radius(r_corners))
    return r_corners, valid, valid >= r_corners
