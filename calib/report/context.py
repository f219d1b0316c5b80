"""What a report is drawn from: the fits, the reference lens, the views and the image, checked.

:func:`make_context` gathers and validates the inputs of
:func:`calib.report.make_report` once; the figures and texts read the
:class:`Context`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.calibration.results import CalibrationResult, ModelComparison
from calib.camera import FloatArray, Intrinsics
from calib.errors import InvalidInputError
from calib.jsonsafe import finite_or_none
from calib.maps.region import corner_radius, distorted_corner_radius, image_corners
from calib.models import LensModel
from calib.planes import Plane, check_plane
from calib.profiles.profile import Profile
from calib.projections import ANGULAR
from calib.projections.angular import angles_of_rays
from calib.simulate import VirtualCamera
from calib.targets.views import View

#: Colours of the fits, in fit order (colour-blind-safe, Okabe-Ito).
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442")


@dataclass(frozen=True)
class Fit:
    """A fitted model as the figures see it (a result, or a bare profile)."""

    name: str
    intrinsics: Intrinsics
    model: LensModel
    result: CalibrationResult | None
    colour: str


@dataclass
class Context:
    """The inputs of one report, checked; figures that cannot be drawn add to ``missing``."""

    profile: Profile
    fits: list[Fit]
    primary: Fit
    comparison: ModelComparison | None
    views: list[View] | None
    image: NDArray[Any] | None
    image_name: str
    truth: VirtualCamera | None
    r_corner: float
    r_points: float | None
    previous: Profile | None = None
    missing: list[tuple[str, str]] = field(default_factory=list)
    #: For an angular (wide-angle) profile: the largest angle from the axis (radians) of
    #: the image corners' rays, and of the calibration points' rays (None when unknown);
    #: both None for a perspective profile, whose field the radii say.
    theta_corner: float | None = None
    theta_points: float | None = None
    #: False when an image corner has no valid ray (the field ends inside the image;
    #: ``theta_corner`` is then the valid angle).
    corners_in_field: bool = True
    #: The camera's measuring planes to draw, ``(name, plane)``, and what they are (the
    #: planes' caption says it, e.g. which profile version their poses are of).
    planes: list[tuple[str, Plane]] = field(default_factory=list)
    planes_note: str = ""

    @property
    def angular(self) -> bool:
        """True when the profile's lens distorts the angle from the axis (its field in theta)."""
        return self.theta_corner is not None

    @property
    def size(self) -> tuple[int, int]:
        return self.profile.image_size

    @property
    def reference(self) -> tuple[str, Intrinsics, LensModel]:
        """The lens the others are compared with: the truth if known, else the profile's."""
        if self.truth is not None:
            return "truth", self.truth.intrinsics, self.truth.model
        return self.primary.name, self.primary.intrinsics, self.primary.model


def make_context(
    profile: Profile,
    result: CalibrationResult | ModelComparison | None,
    views: Sequence[View] | None,
    image: NDArray[Any] | None,
    image_name: str,
    truth: VirtualCamera | Profile | None,
    previous: Profile | None = None,
    planes: Mapping[str, Plane] | None = None,
    planes_note: str = "",
) -> Context:
    """The checked :class:`Context` of a report's inputs.

    The arguments are those of :func:`calib.report.make_report`. The fits are
    the result's (one, or every model of a comparison); the profile's own fit
    comes first when the result holds none equal to it. Views default to those
    the result keeps.

    Raises:
        InvalidInputError: an image of another size than the profile's, views
            that do not belong to the result (other point counts or names), or a plane
            of another image size.
    """
    plane_list = list((planes or {}).items())
    for name, plane in plane_list:
        try:
            check_plane(profile, plane)
        except InvalidInputError as exc:
            raise InvalidInputError(f"plane {name!r}: {exc}") from exc
    comparison = result if isinstance(result, ModelComparison) else None
    results: dict[str, CalibrationResult] = (
        dict(result.fits) if isinstance(result, ModelComparison) else {}
    )
    if isinstance(result, CalibrationResult):
        results[result.name] = result
    fits = [
        Fit(k, r.intrinsics, r.model, r, PALETTE[i % len(PALETTE)])
        for i, (k, r) in enumerate(results.items())
    ]
    primary = _matching_fit(profile, fits)
    if primary is None:
        name = str(profile.quality.get("fit") or profile.model.id)
        primary = Fit(name, profile.intrinsics, profile.model, None, "#000000")
        fits.insert(0, primary)
    if image is not None and (image.ndim not in (2, 3) or image.shape[1::-1] != profile.image_size):
        raise InvalidInputError(
            f"the image is {image.shape[1::-1]} but the profile is for {profile.image_size}"
        )
    view_list = None if views is None else list(views)
    if view_list is not None and primary.result is not None:
        _check_views(view_list, primary.result)
    if view_list is None and primary.result is not None:
        view_list = kept_views(primary.result)
    if isinstance(truth, Profile):
        truth = camera_of(truth.intrinsics, truth.model, truth.image_size, "truth")
    r_points = primary.result.r_points if primary.result is not None else None
    if r_points is None and isinstance(profile.quality.get("r_points"), int | float):
        r_points = float(profile.quality["r_points"])
    angular = profile.model.projection == ANGULAR
    corner_angle, corners_in_field = _corner_angle(profile) if angular else (math.nan, True)
    return Context(
        profile=profile,
        fits=fits,
        primary=primary,
        comparison=comparison,
        views=view_list,
        image=image,
        image_name=image_name,
        truth=truth,
        r_corner=_corner_radius(profile.intrinsics, profile.model, profile.image_size),
        r_points=r_points,
        previous=previous,
        theta_corner=corner_angle if angular else None,
        corners_in_field=corners_in_field,
        theta_points=_points_angle(profile, view_list, r_points) if angular else None,
        planes=plane_list,
        planes_note=planes_note,
    )


def kept_views(result: CalibrationResult) -> list[View] | None:
    """The views a result keeps (its corners and target points), or None.

    With them a report needs no images; None for a result written before results
    kept them.
    """
    if result.image_points is None or result.object_points is None:
        return None
    s = result.view_starts
    return [
        View(v.name, result.object_points[a:b], result.image_points[a:b], v.sha256)
        for v, a, b in zip(result.views, s[:-1], s[1:], strict=True)
    ]


def _matching_fit(profile: Profile, fits: list[Fit]) -> Fit | None:
    """The fit the profile was made from: same model, parameters and intrinsics."""
    for fit in sorted(fits, key=lambda f: f.name != profile.quality.get("fit")):
        if fit.model.to_dict() == profile.model.to_dict() and fit.intrinsics == profile.intrinsics:
            return fit
    return None


def _check_views(views: list[View], result: CalibrationResult) -> None:
    names = [v.name for v in views]
    expected = [v.name for v in result.views]
    count = sum(len(v.image_points) for v in views)
    if names != expected or count != len(result.residuals):
        raise InvalidInputError(
            f"the views ({len(views)}: {names[:4]}..., {count} points) are not those of the "
            f"result ({len(expected)}: {expected[:4]}..., {len(result.residuals)} points)"
        )


def _corner_radius(intr: Intrinsics, model: LensModel, size: tuple[int, int]) -> float:
    """Undistorted radius of the farthest image corner.

    The model's valid radius when a corner has no pre-image.
    """
    r = corner_radius(intr, model, size)
    if math.isfinite(r):
        return r
    valid = float(model.valid_radius())
    if math.isfinite(valid):
        return valid
    return distorted_corner_radius(intr, size)


def ray_angles(K: Intrinsics, model: LensModel, pixels: FloatArray) -> FloatArray:
    """The angle from the axis (radians) of the rays of raw pixels ``(..., 2)``; NaN if none."""
    rays, ok = model.undistort_rays(K.normalized_from_pixels(pixels))
    theta, _ = angles_of_rays(rays)
    return np.where(ok, theta, np.nan)


def _corner_angle(profile: Profile) -> tuple[float, bool]:
    """The largest angle from the axis of the image corners' rays, and whether all have one.

    The valid angle (and False) when a corner has no valid ray.
    """
    theta = ray_angles(profile.intrinsics, profile.model, image_corners(profile.image_size))
    if np.isfinite(theta).all():
        return float(theta.max()), True
    return float(profile.model.valid_angle()), False


def _points_angle(
    profile: Profile, views: list[View] | None, r_points: float | None
) -> float | None:
    """The largest angle from the axis of the calibration points' rays, as the profile sees them.

    From the views' corners when there are views, else the model's own ``theta2`` (the
    points' largest angle, for a piecewise-theta fit), else the perspective ``r_points``.
    """
    if views:
        uv = np.concatenate([v.image_points for v in views])
        theta = ray_angles(profile.intrinsics, profile.model, uv)
        if np.isfinite(theta).any():
            return float(np.nanmax(theta))
    theta2 = profile.model.options.get("theta2")
    if isinstance(theta2, int | float):
        return float(theta2)
    return None if r_points is None else math.atan(r_points)


def camera_of(
    K: Intrinsics, model: LensModel, size: tuple[int, int], name: str = "reference"
) -> VirtualCamera:
    """A lens as the 'true camera' of :func:`calib.simulate.straight_lines` (no poses)."""
    none = np.zeros((0, 3))
    return VirtualCamera(K, model, none, none, none, size, name=name)


def number_dict(value: Any) -> dict[str, float]:
    """The finite numbers of a dict (e.g. a profile's per-view RMS), keyed by str."""
    if not isinstance(value, dict):
        return {}
    return {str(k): n for k, v in value.items() if (n := finite_or_none(v)) is not None}
