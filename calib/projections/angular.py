"""The angular projection of wide-angle lenses: a ray's angle ``theta`` from the optical axis.

An angular lens model distorts ``theta`` (not ``r = tan(theta)``): the distorted
normalized radius is ``r_d = theta h(theta)`` along the ray's azimuth ``phi``, so
``x_d = r_d (cos phi, sin phi)``. A ray at 90 degrees or more has no point on the
z = 1 plane (no perspective pre-image) but a perfectly good distorted image.
These helpers convert between rays, perspective points and ``(theta, phi)``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray

#: A quarter turn: rays at this angle or beyond have no perspective pre-image.
RIGHT_ANGLE = 0.5 * math.pi


def theta_of_radius(r: FloatArray) -> FloatArray:
    """The angle from the axis of perspective radii ``r = tan(theta)``."""
    out: FloatArray = np.arctan(r)
    return out


def theta_over_radius(r: FloatArray) -> FloatArray:
    """``atan(r) / r``, 1 at r = 0 (the series below 1e-4, exact to rounding there)."""
    r = np.asarray(r, dtype=np.float64)
    small = np.abs(r) < 1e-4
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(small, 1.0 - r * r / 3.0, np.arctan(r) / np.where(small, 1.0, r))
    return np.asarray(out, dtype=np.float64)


def angles_of_rays(rays: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(theta, rho)`` of rays ``(..., 3)``: the angle from +z and the ray's lateral length.

    ``rho = hypot(X, Y)`` over the ray's length gives ``sin(theta)``; the
    direction of ``(X, Y)`` is the azimuth.
    """
    lateral = np.hypot(rays[..., 0], rays[..., 1])
    theta: FloatArray = np.arctan2(lateral, rays[..., 2])
    return theta, lateral


def rays_of_angles(theta: FloatArray, direction: FloatArray) -> FloatArray:
    """Unit rays ``(..., 3)`` at angle ``theta`` from the axis along unit 2-D ``direction``."""
    s = np.sin(theta)
    out = np.empty((*np.shape(theta), 3))
    out[..., 0] = s * direction[..., 0]
    out[..., 1] = s * direction[..., 1]
    out[..., 2] = np.cos(theta)
    return out


def unit_directions(xy: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(|xy|, xy / |xy|)`` with the direction (1, 0) at the origin."""
    r = np.hypot(xy[..., 0], xy[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.where((r > 0)[..., None], xy / r[..., None], np.array([1.0, 0.0]))
    return r, d


def perspective_of_angles(
    theta: FloatArray, direction: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Perspective points ``tan(theta) direction`` and the mask ``theta < 90 deg`` (NaN beyond)."""
    ok = theta < RIGHT_ANGLE
    with np.errstate(invalid="ignore"):
        r = np.where(ok, np.tan(np.where(ok, theta, 0.0)), np.nan)
    return direction * r[..., None], ok
