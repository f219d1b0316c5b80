"""Plane points to raw pixels and back through a profile's lens, with their derivatives.

Everything goes through the lens model's ray interface (``distort_rays`` /
``undistort_rays``, calib/models/base.py), so a model of any projection (perspective
or angular) measures on planes unchanged: a plane point is a camera-frame ray
``R X + t``, distorted and taken to pixels by the intrinsics; a raw pixel is
unprojected to its unit ray, which meets the plane where ``n . (s v - t) = 0``, in
front of the camera (``s > 0``) or not at all.

The derivatives (by the plane point, the pose and the profile's parameters) are
central differences of that one projection: the same code for every model, exact to
about 1e-9 relative (steps of :data:`RELATIVE_STEP`), which first-order
uncertainties do not notice.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray, Intrinsics
from calib.models.base import LensModel
from calib.points import rotation_matrix
from calib.profiles.profile import INTRINSIC_NAMES, Profile

#: Central-difference step, relative to ``1 + |value|`` of each variable.
RELATIVE_STEP = 1e-6


def project_plane(
    intrinsics: Intrinsics,
    model: LensModel,
    pose: FloatArray,
    points: FloatArray,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Raw pixels ``(N, 2)`` of plane-frame points ``(N, 3)`` and their mask.

    ``pose`` is ``(rvec, tvec)`` as one ``(6,)`` vector. Pixels are NaN where the
    point is behind the camera or beyond the lens's valid field.
    """
    R = rotation_matrix(pose[:3])
    return pixels_of_rays(intrinsics, model, points @ R.T + pose[3:])


def pixels_of_rays(
    intrinsics: Intrinsics, model: LensModel, rays: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Raw pixels ``(..., 2)`` of camera-frame rays ``(..., 3)`` and their mask (NaN: none)."""
    xy_d, ok = model.distort_rays(rays)
    return intrinsics.pixels_from_normalized(xy_d), ok


def intersect_plane(
    intrinsics: Intrinsics, model: LensModel, pose: FloatArray, pixels: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Plane coordinates ``(N, 2)`` (mm) where raw pixels' rays ``(N, 2)`` meet the plane.

    NaN and False where the pixel has no ray (beyond the valid field) or its ray
    meets the plane behind the camera or not at all (parallel).
    """
    R = rotation_matrix(pose[:3])
    t = pose[3:]
    rays, ok = model.undistort_rays(intrinsics.normalized_from_pixels(pixels))
    n = R[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        s = float(n @ t) / (rays @ n)
        ok = ok & np.isfinite(s) & (s > 0)
        cam = rays * np.where(ok, s, np.nan)[:, None]
    plane = (cam - t) @ R  # R^T (X_cam - t), row-wise
    return np.where(ok[:, None], plane[:, :2], np.nan), ok


def parameter_names(profile: Profile) -> tuple[str, ...]:
    """The profile's parameters in the order of its covariance (or without ``r2``).

    ``alpha, gamma, beta, u0, v0``, the model's ``param_names``, and ``r2`` when the
    profile's covariance has it.
    """
    names = (*INTRINSIC_NAMES, *profile.model.param_names)
    cov = profile.covariance
    if cov is not None and cov.parameters and cov.parameters[-1] == "r2":
        names = (*names, "r2")
    return names


def parameter_vector(profile: Profile, names: Sequence[str]) -> FloatArray:
    """The values of ``names`` (:func:`parameter_names`) for the profile."""
    K = profile.intrinsics.to_dict()
    params = profile.model.params
    options = profile.model.options
    return np.array(
        [K[n] if n in K else params[n] if n in params else float(options[n]) for n in names]
    )


def camera_of(
    profile: Profile, names: Sequence[str], theta: FloatArray
) -> tuple[Intrinsics, LensModel]:
    """The profile's camera with the parameters ``names`` set to ``theta``."""
    values = dict(zip(names, theta.tolist(), strict=True))
    K = Intrinsics(*(values[n] for n in INTRINSIC_NAMES))
    model = profile.model
    params = [values[n] for n in model.param_names]
    r2 = {"r2": values["r2"]} if "r2" in values else {}
    return K, model.with_params(params, **r2)


@dataclass(frozen=True)
class Derivatives:
    """Pixels of plane points and their derivatives.

    Attributes:
        pixels: ``(N, 2)``; NaN where not ``valid``.
        valid: ``(N,)``.
        by_point: ``(N, 2, 2)`` d pixel / d (X, Y) of the plane point.
        by_pose: ``(N, 2, 6)`` d pixel / d (rvec, tvec).
        by_params: ``(N, 2, M)`` d pixel / d profile parameters, or None.
    """

    pixels: FloatArray
    valid: NDArray[np.bool_]
    by_point: FloatArray
    by_pose: FloatArray
    by_params: FloatArray | None


def derivatives(
    profile: Profile,
    pose: FloatArray,
    points: FloatArray,
    names: Sequence[str] | None = None,
) -> Derivatives:
    """Pixels of plane-frame points ``(N, 3)`` and their derivatives (central differences).

    Args:
        profile: the camera.
        pose: ``(6,)`` ``(rvec, tvec)``.
        points: ``(N, 3)`` points in the plane's frame.
        names: the profile parameters to differentiate by (:func:`parameter_names`),
            or None for none.
    """
    K, model = profile.intrinsics, profile.model
    q, ok = project_plane(K, model, pose, points)

    def along(f: object, x0: FloatArray) -> FloatArray:
        cols = []
        for i in range(len(x0)):
            h = RELATIVE_STEP * (1.0 + abs(float(x0[i])))
            plus, minus = x0.copy(), x0.copy()
            plus[i] += h
            minus[i] -= h
            cols.append((f(plus) - f(minus)) / (2.0 * h))  # type: ignore[operator]
        return np.stack(cols, axis=-1) if cols else np.zeros((*q.shape, 0))

    by_pose = along(lambda p: project_plane(K, model, p, points)[0], pose)
    by_point = np.empty((len(points), 2, 2))
    for i in range(2):
        h = RELATIVE_STEP * (1.0 + np.abs(points[:, i]))
        plus, minus = points.copy(), points.copy()
        plus[:, i] += h
        minus[:, i] -= h
        diff = project_plane(K, model, pose, plus)[0] - project_plane(K, model, pose, minus)[0]
        by_point[:, :, i] = diff / (2.0 * h[:, None])
    by_params = None
    if names is not None:
        theta = parameter_vector(profile, names)
        by_params = along(
            lambda th: project_plane(*camera_of(profile, names, th), pose, points)[0], theta
        )
    return Derivatives(q, ok, by_point, by_pose, by_params)
