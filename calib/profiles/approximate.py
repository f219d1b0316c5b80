"""A lens of another model standing in for a profile's: for a format that cannot hold it, or for speed.

Three approximations, one rule (:func:`approximation_for`) saying which a written format needs:

- OpenCV's (k1, k2, p1, p2, k3) vector cannot hold a piecewise or an r1r2 lens:
  :func:`approximate_opencv` fits that vector (the ``opencv5`` model) for OpenCV/ROS YAML;
- OpenCV's fisheye vector (k1, k2, k3, k4) cannot hold a ``piecewise-theta`` lens:
  :func:`approximate_fisheye` fits ``kannala-brandt`` for fisheye YAML;
- a ``kannala-brandt`` lens (OpenCV's fisheye) has only an iterative inverse:
  :func:`approximate_closed_form` fits ``piecewise-theta`` (closed-form inverse) to it,
  for our JSON.

Each keeps the intrinsics and says how far the two lenses are apart: the largest
distance, in raw-image pixels, between where the two image the same ray, over a
dense grid of the image's pixels that have a valid ray (:data:`GRID_COLUMNS` along
the width; rays 90 degrees or more off axis included for angular lenses). Every
model here is affine in its parameters at fixed options, so the fit is linear least
squares in pixels: no starting point, one answer. Above the deviation limit
(default :data:`MAX_DEVIATION_PX`) the approximation is refused: a profile that far
off is not the calibration any more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.camera import FloatArray, Intrinsics
from calib.errors import InvalidInputError
from calib.models import AngularModel, LensModel, make_model
from calib.models.piecewise_theta import DEFAULT_THETA_SEGMENTS
from calib.profiles.formats import interchange_vector
from calib.profiles.profile import Profile
from calib.projections import ANGULAR
from calib.projections.angular import angles_of_rays, unit_directions
from calib.projections.perspective import normalized_of_rays

#: The largest deviation (px) an approximation may have by default: a
#: fraction of a typical calibration's RMS reprojection error (0.1-0.3 px).
MAX_DEVIATION_PX = 0.05
#: Grid of raw pixels the fit and the deviation are computed on (along the width).
GRID_COLUMNS = 64
#: The most segments :func:`approximate_closed_form` tries for ``piecewise-theta``.
MAX_THETA_SEGMENTS = 8

#: What each approximation writes, as the messages name it.
_OPENCV = "OpenCV's (k1, k2, p1, p2, k3)"
_FISHEYE = "OpenCV's fisheye (k1, k2, k3, k4)"


@dataclass(frozen=True)
class Approximation:
    """A profile of another lens model standing in for one.

    Attributes:
        profile: the approximating profile (same intrinsics, size and quality; the
            quality records ``approximated_from`` and ``approximation_max_px``).
        max_deviation_px: the largest distance between the two lenses' images of one ray (px).
        rms_deviation_px: the RMS of that distance over the grid (px).
        points: how many grid pixels the fit used.
        by: what approximates, in words (e.g. ``OpenCV's fisheye (k1, k2, k3, k4)``).
    """

    profile: Profile
    max_deviation_px: float
    rms_deviation_px: float
    points: int
    by: str = _OPENCV


def approximation_for(
    profile: Profile, fmt: str, max_deviation_px: float = MAX_DEVIATION_PX
) -> Approximation | None:
    """The approximation a profile written as ``fmt`` takes under ``--approximate``, or None.

    OpenCV/ROS YAML of a lens neither OpenCV vector holds: the fisheye vector for an
    angular lens, (k1, k2, p1, p2, k3) otherwise; our JSON of an angular lens with an
    iterative inverse (``kannala-brandt``): ``piecewise-theta``. None when the format
    holds the lens as it is.

    Raises:
        InvalidInputError: the approximation deviates more than ``max_deviation_px``
            (see the functions it calls).
    """
    fit = _APPROXIMATIONS.get(approximation_target(profile.model, fmt) or "")
    return None if fit is None else fit(profile, max_deviation_px)


def approximation_target(model: LensModel, fmt: str) -> str | None:
    """The model id :func:`approximation_for` fits for ``model`` written as ``fmt``, or None."""
    if fmt == "json":
        closed = model.projection != ANGULAR or model.closed_form_inverse
        return None if closed else "piecewise-theta"
    if interchange_vector(model) is not None:
        return None
    return "kannala-brandt" if model.projection == ANGULAR else "opencv5"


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
    _check_limit(max_deviation_px)
    if profile.model.opencv_coefficients() is not None:
        return Approximation(profile, 0.0, 0.0, 0)
    template = make_model("opencv5", dict.fromkeys(("k1", "k2", "p1", "p2", "k3"), 0.0))
    rays, raw = _valid_rays(profile, front_only=True)
    return _approximation(profile, template, rays, raw, max_deviation_px, _OPENCV)


def approximate_fisheye(
    profile: Profile, max_deviation_px: float = MAX_DEVIATION_PX
) -> Approximation:
    """Fit OpenCV's fisheye vector (``kannala-brandt``) to ``profile``'s lens.

    Over every grid pixel with a valid ray (beyond 90 degrees too); a
    ``kannala-brandt`` lens comes back as it is (deviation 0).

    Raises:
        InvalidInputError: as :func:`approximate_opencv`.
    """
    _check_limit(max_deviation_px)
    if profile.model.fisheye_coefficients() is not None:
        return Approximation(profile, 0.0, 0.0, 0, _FISHEYE)
    rays, raw = _valid_rays(profile)
    template = make_model("kannala-brandt")
    return _approximation(profile, template, rays, raw, max_deviation_px, _FISHEYE)


def approximate_closed_form(
    profile: Profile, max_deviation_px: float = MAX_DEVIATION_PX, segments: int | None = None
) -> Approximation:
    """Fit ``piecewise-theta`` (closed-form inverse) to ``profile``'s angular lens.

    ``theta2`` is the largest angle from the axis of the valid grid pixels; with
    ``segments`` None the fewest segments from :data:`DEFAULT_THETA_SEGMENTS` to
    :data:`MAX_THETA_SEGMENTS` within the limit are taken. A lens that already has
    a closed-form inverse comes back as it is (deviation 0).

    Raises:
        InvalidInputError: a lens that is not angular, or no fit within the limit
            (the best one's deviation named), as :func:`approximate_opencv`.
    """
    _check_limit(max_deviation_px)
    model = profile.model
    if model.projection != ANGULAR:
        raise InvalidInputError(
            f"piecewise-theta approximates angular (wide-angle) lenses, not {model.id!r}"
        )
    if model.closed_form_inverse:
        return Approximation(profile, 0.0, 0.0, 0, model.id)
    rays, raw = _valid_rays(profile)
    theta2 = float(angles_of_rays(rays)[0].max())
    counts = (
        [segments]
        if segments is not None
        else list(range(DEFAULT_THETA_SEGMENTS, MAX_THETA_SEGMENTS + 1))
    )
    for k in counts:
        template = make_model("piecewise-theta", None, theta2=theta2, segments=k)
        by = f"piecewise-theta-{k} (closed-form inverse)"
        instead = f"keep the {model.id} profile (its iterative inverse)"
        try:
            return _approximation(profile, template, rays, raw, max_deviation_px, by, instead)
        except InvalidInputError:
            if k == counts[-1]:
                raise
    raise AssertionError("unreachable")  # pragma: no cover


def _check_limit(max_deviation_px: float) -> None:
    if not (max_deviation_px > 0 and np.isfinite(max_deviation_px)):
        raise InvalidInputError(
            f"the deviation limit must be a positive number of px, got {max_deviation_px!r}"
        )


def _valid_rays(profile: Profile, front_only: bool = False) -> tuple[FloatArray, FloatArray]:
    """Unit rays ``(n, 3)`` of the grid pixels with a valid ray, and those pixels ``(n, 2)``.

    ``front_only``: rays less than 90 degrees off axis (a perspective target has no
    image of the others).
    """
    K, model = profile.intrinsics, profile.model
    w, h = profile.image_size
    rows = max(2, round(GRID_COLUMNS * h / w))
    u, v = np.meshgrid(np.linspace(-0.5, w - 0.5, GRID_COLUMNS), np.linspace(-0.5, h - 0.5, rows))
    raw = np.stack([u.ravel(), v.ravel()], axis=-1)
    rays, ok = model.undistort_rays(K.normalized_from_pixels(raw))
    ok &= np.isfinite(rays).all(axis=-1)
    if front_only:
        ok &= rays[:, 2] > 0
    if ok.sum() < 10:
        raise InvalidInputError(
            f"the {model.id!r} lens has only {int(ok.sum())} valid grid pixels to fit on"
        )
    return rays[ok], raw[ok]


def _design(template: LensModel, rays: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(x_d, D)``: the template's distorted points ``(n, 2)`` of the rays and ``d x_d/d p``.

    Exact for every target here: their distortion is affine in the parameters.
    """
    if isinstance(template, AngularModel):
        theta, _ = angles_of_rays(rays)
        _, direction = unit_directions(rays[:, :2])
        x_d = direction * template.distorted_radius(theta)[:, None]
        dp = theta[:, None] * template.angle_param_jacobian(theta)
        return x_d, direction[:, :, None] * dp[:, None, :]
    xy, _ = normalized_of_rays(rays)
    _, dp_xy = template.jacobian(xy)
    assert dp_xy is not None
    return template.distort(xy), dp_xy


def _approximation(
    profile: Profile,
    template: LensModel,
    rays: FloatArray,
    raw: FloatArray,
    max_deviation_px: float,
    by: str,
    instead: str = "use the JSON profile",
) -> Approximation:
    """The least-squares fit of ``template``'s parameters in pixels, checked and stated.

    ``instead``: what the refusal advises doing instead.
    """
    K, model = profile.intrinsics, profile.model
    x_d, dp = _design(template, rays)
    A2 = K.K[:2, :2]
    design = np.einsum("ij,njp->nip", A2, dp).reshape(-1, dp.shape[-1])
    target = (raw - K.pixels_from_normalized(x_d)).reshape(-1)
    delta, *_ = np.linalg.lstsq(design, target, rcond=None)
    fitted = template.with_params(template.vector + delta)
    reach = float(angles_of_rays(rays)[0].max())
    if fitted.valid_angle() < reach:
        raise InvalidInputError(
            f"the closest {by} lens to the {model.id!r} lens folds over inside the image "
            f"(it stops increasing {math.degrees(fitted.valid_angle()):.4g} degrees from the "
            f"axis, the image reaches {math.degrees(reach):.4g}): it cannot stand in for it; "
            f"{instead}"
        )
    distance = _distance(K, fitted, rays, raw)
    worst, rms = float(distance.max()), float(np.sqrt(np.mean(distance**2)))
    if worst > max_deviation_px:
        raise InvalidInputError(
            f"the closest {by} lens to the {model.id!r} lens deviates up to {worst:.3g} px "
            f"(RMS {rms:.3g} px) over the valid image area, more than the limit of "
            f"{max_deviation_px:g} px: refused; {instead} or raise the limit"
        )
    quality = {**profile.quality, "approximated_from": model.id, "approximation_max_px": worst}
    if "fit" in quality:  # the fit it names is the one approximated, not this lens
        segments = fitted.options.get("segments")
        quality["fit"] = fitted.id if segments is None else f"{fitted.id}-{segments}"
    approx = Profile(K, fitted, profile.image_size, quality)
    return Approximation(approx, worst, rms, len(raw), by)


def _distance(K: Intrinsics, fitted: LensModel, rays: FloatArray, raw: FloatArray) -> FloatArray:
    """Pixels between where ``fitted`` images each ray and the raw pixel it came from."""
    x_d, ok = fitted.distort_rays(rays)
    out = np.linalg.norm(K.pixels_from_normalized(np.where(ok[:, None], x_d, 0.0)) - raw, axis=-1)
    return np.where(ok, out, np.inf)


#: The approximation that fits each target model (:func:`approximation_target`).
_APPROXIMATIONS = {
    "opencv5": approximate_opencv,
    "kannala-brandt": approximate_fisheye,
    "piecewise-theta": approximate_closed_form,
}
