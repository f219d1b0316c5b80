"""What a profile must be before it is served: a camera a line can have.

A profile read from outside (an import, a file) is checked before it is stored or
used: its image size within bounds, a plausible camera (:func:`calib.camera.implausible_camera`,
the rule a calibration's start obeys too), a principal point near the image, and a
lens model that is finite and increasing over the image (model.md section 4).
"""

from __future__ import annotations

import math

import numpy as np

from calib.camera import MAX_IMAGE_SIDE, implausible_camera
from calib.errors import InvalidInputError
from calib.maps.region import distorted_corner_radius
from calib.profiles.profile import Profile


def check_profile(
    profile: Profile, max_pixels: int | None = None, max_side: int = MAX_IMAGE_SIDE
) -> None:
    """Refuse a profile no camera of a line can have.

    Args:
        profile: the profile to check.
        max_pixels: the most pixels its image may have (None: no bound beyond ``max_side``).
        max_side: the longest image side it may have.

    Raises:
        InvalidInputError: naming what is implausible: an image over the bounds, focal
            lengths no camera has, a principal point beyond one image size of the
            image, or a lens model that is not finite and increasing out to at least
            half the distorted radius of the image corners.
    """
    w, h = profile.image_size
    if w > max_side or h > max_side or (max_pixels is not None and w * h > max_pixels):
        limit = f"{max_side} a side" + ("" if max_pixels is None else f", {max_pixels} pixels")
        raise InvalidInputError(f"image_size {w}x{h} is over the limit ({limit})")
    K = profile.intrinsics
    why = implausible_camera(K.alpha, K.beta, (w, h))
    if why is not None:
        raise InvalidInputError(f"the camera is implausible: {why}")
    if not (-w <= K.u0 <= 2 * w and -h <= K.v0 <= 2 * h):
        raise InvalidInputError(
            f"principal point ({K.u0:g}, {K.v0:g}) is far outside the {w}x{h} image"
        )
    # the distorted radius of the farthest image corner, and the model out to 3 times it
    r_corner = distorted_corner_radius(K, (w, h))
    try:
        with np.errstate(all="ignore"):
            r_valid = float(profile.model.valid_radius(3 * r_corner))
            radii = np.linspace(0.0, r_valid, 64)
            distorted = profile.model.distort(np.stack([radii, np.zeros_like(radii)], axis=-1))
        reach = float(np.max(np.abs(distorted[:, 0]))) if np.isfinite(distorted).all() else 0.0
    except (ArithmeticError, IndexError, ValueError):  # coefficients beyond what it evaluates
        r_valid, reach = math.nan, 0.0
    if not np.isfinite(r_valid) or reach < 0.5 * r_corner:
        raise InvalidInputError(
            f"the {profile.model.id} lens model is not finite and increasing over the image "
            f"(valid to a distorted radius {reach:.3g}, the image corners are at "
            f"{r_corner:.3g} in normalized coordinates); its coefficients are implausible"
        )
