"""calib: camera calibration with piecewise radial distortion models.

The library layer of the undistortion service: cameras, lens models and their
inverses, calibration, remap tables and simulation. It imports numpy, scipy,
numba and OpenCV, never the service.
"""

from calib import errors
from calib.camera import Intrinsics
from calib.models import MODELS, LensModel, make_model, model_from_dict
from calib.points import (
    distort_points,
    project_points,
    undistort_points,
    undistort_points_to_rays,
)

__all__ = [
    "MODELS",
    "Intrinsics",
    "LensModel",
    "distort_points",
    "errors",
    "make_model",
    "model_from_dict",
    "project_points",
    "undistort_points",
    "undistort_points_to_rays",
]
