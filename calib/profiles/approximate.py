"""The closest OpenCV lens to one OpenCV cannot express, for exporting to OpenCV/ROS YAML.

OpenCV's (k1, k2, p1, p2, k3) vector cannot hold a piecewise or an r1r2 lens.
:func:`approximate_opencv` fits that vector (the ``opencv5`` model, same
intrinsics) to a profile's lens over the valid image area and says how far the
two are apart: the largest distance, in raw-image pixels, between where the two
lenses image the same undistorted ray, over a dense grid of the image's pixels
that have a valid undistortion. The fit is linear least squares in pixels
(``opencv5.distort`` is linear in its coefficients), so it needs no starting
point and has one answer. Above :data:`MAX_DEVIATION_PX` the approximation is
refused: a profile that far off is not the calibration any more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.errors import InvalidInputError
from calib.models import make_model
from calib.profiles.profile import Profile

#: The largest deviation (px) an exported approximation may have by default: a
#: fraction of a typical calibration's RMS reprojection error (0.1-0.3 px).
MAX_DEVIATION_PX = 0.05
#: Grid of raw pixels the fit and the deviation are computed on (along the width).
GRID_COLUMNS = 64


@dataclass(frozen=True)
class Approximation:
    """An OpenCV-expressible profile standing in for another one.

    Attributes:
        profile: the ``opencv5`` profile (same intrinsics, size and quality; the
            quality records ``approximated_from`` and ``approximation_max_px``).
        max_deviation_px: the largest distance between the two lenses' images of one ray (px).
        rms_deviation_px: the RMS of that distance over the grid (px).
        points: how many grid pixels the fit used.
    """

    profile: Profile
    max_deviation_px: float
    rms_deviation_px: float
    points: int


def approximate_opencv(
    profile: Profile, max_deviation_px: float = MAX_DEVIATION_PX
) -> Approximation:
    """Fit OpenCV's distortion vector to ``profile``'s lens over its valid image area.

    A lens OpenCV can already express comes back as it is (deviation 0).

    Args:
        profile: the calibration to approximate.
        max_deviation_px: refuse above this largest deviation (px).

    Returns:
        The :class:`Approximation`.

    Raises:
        InvalidInputError: the best fit deviates more than ``max_deviation_px``
            somewhere in the valid image area, or folds over inside it (its
            ``r f(r)`` stops increasing), or the lens has too few valid pixels.
    """
    if not (max_deviation_px > 0 and np.isfinite(max_deviation_px)):
        raise InvalidInputError(
            f"the deviation limit must be a positive number of px, got {max_deviation_px!r}"
        )
    if profile.model.opencv_coefficients() is not None:
        return Approximation(profile, 0.0, 0.0, 0)
    K, model = profile.intrinsics, profile.model
    w, h = profile.image_size
    rows = max(2, round(GRID_COLUMNS * h / w))
    u, v = np.meshgrid(np.linspace(-0.5, w - 0.5, GRID_COLUMNS), np.linspace(-0.5, h - 0.5, rows))
    raw = np.stack([u.ravel(), v.ravel()], axis=-1)
    xy, ok = model.undistort(K.normalized_from_pixels(raw))
    radius = np.hypot(xy[:, 0], xy[:, 1])
    ok &= np.isfinite(radius) & (radius <= model.valid_radius())
    if ok.sum() < 10:
        raise InvalidInputError(
            f"the {model.id!r} lens has only {int(ok.sum())} valid grid pixels to fit OpenCV's model on"
        )
    xy, raw = xy[ok], raw[ok]
    # pixels = K (xy + D(xy) theta): linear in theta, fitted in pixels
    cv = make_model("opencv5", dict.fromkeys(("k1", "k2", "p1", "p2", "k3"), 0.0))
    _, dp = cv.jacobian(xy)
    assert dp is not None
    A2 = K.K[:2, :2]
    design = np.einsum("ij,njp->nip", A2, dp).reshape(-1, 5)
    target = (raw - K.pixels_from_normalized(xy)).reshape(-1)
    theta, *_ = np.linalg.lstsq(design, target, rcond=None)
    fitted = make_model("opencv5", dict(zip(cv.param_names, theta.tolist(), strict=True)))
    distance = np.linalg.norm(K.pixels_from_normalized(fitted.distort(xy)) - raw, axis=-1)
    worst, rms = float(distance.max()), float(np.sqrt(np.mean(distance**2)))
    reach = float(radius[ok].max())
    if fitted.valid_radius(reach) < reach:
        raise InvalidInputError(
            f"the closest OpenCV model to the {model.id!r} lens folds over inside the image "
            f"(r f(r) stops increasing at r = {fitted.valid_radius(reach):.4g} < {reach:.4g}): "
            "it cannot stand in for it; use the JSON profile"
        )
    if worst > max_deviation_px:
        raise InvalidInputError(
            f"the closest OpenCV model (k1, k2, p1, p2, k3) to the {model.id!r} lens deviates "
            f"up to {worst:.3g} px (RMS {rms:.3g} px) over the valid image area, more than the "
            f"limit of {max_deviation_px:g} px: refused; use the JSON profile or raise the limit"
        )
    quality = {
        **profile.quality,
        "approximated_from": model.id,
        "approximation_max_px": worst,
    }
    approx = Profile(K, fitted, profile.image_size, quality)
    return Approximation(approx, worst, rms, int(ok.sum()))
