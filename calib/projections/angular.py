"""The angular projection of wide-angle lenses: a ray's angle ``theta`` from the optical axis.

An angular lens model distorts ``theta`` (not ``r = tan(theta)``): the distorted
normalized radius is ``r_d = theta h(theta)`` along the ray's azimuth ``phi``, so
``x_d = r_d (cos phi, sin phi)``. A ray at 90 degrees or more has no point on the
z = 1 plane (no perspective pre-image) but a perfectly good distorted image.
These helpers convert between rays, perspective points and ``(theta, phi)``.
"""

from __future__ import annotations

import math

import numba as nb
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


# tan on [-pi/4, pi/4] as z + z^3 P(z^2) / Q(z^2) (Q monic), and pi/4 in three
# parts for the reduction: Cephes' tan.c (S. L. Moshier), exact to 2 ulp on
# [0, 90 deg) against numpy's tan (tests/calib/test_projections.py).
_TAN_P = (-1.30936939181383777646e4, 1.15351664838587416140e6, -1.79565251976484877988e7)
_TAN_Q = (
    1.36812963470692954678e4,
    -1.32089234440210967447e6,
    2.50083801823357915839e7,
    -5.38695755929454629881e7,
)
_PIO4_1, _PIO4_2, _PIO4_3 = (
    7.853981554508209228515625e-1,
    7.94662735614792836714e-9,
    3.06161699786838294307e-17,
)


@nb.njit(cache=True, inline="always", error_model="numpy")
def tan_quadrant(theta: float) -> float:
    """``tan(theta)`` for ``0 <= theta < 90 deg``, branch-free (a loop around it vectorises).

    numba's ``math.tan`` is a library call that keeps a point loop scalar; this
    is Cephes' rational approximation, reduced to ``|z| <= pi/4`` by a select
    (``tan(theta) = -1 / tan(theta - pi/2)`` above 45 degrees). Meaningless
    outside ``[0, 90 deg)``.
    """
    far = theta > 0.25 * math.pi
    y = 2.0 if far else 0.0
    z = ((theta - y * _PIO4_1) - y * _PIO4_2) - y * _PIO4_3
    zz = z * z
    p = (_TAN_P[0] * zz + _TAN_P[1]) * zz + _TAN_P[2]
    q = (((zz + _TAN_Q[0]) * zz + _TAN_Q[1]) * zz + _TAN_Q[2]) * zz + _TAN_Q[3]
    t = z + z * (zz * p / q)
    return -1.0 / t if far else t


# atan on [0, 1] as x + x^3 P(x^2) / Q(x^2) (Q monic), above 0.66 about pi/4 by
# x -> (x - 1) / (x + 1): Cephes' atan.c (S. L. Moshier), exact to 1 ulp against
# numpy's arctan (tests/calib/test_projections.py).
_ATAN_P = (
    -8.750608600031904122785e-1,
    -1.615753718733365076637e1,
    -7.500855792314704667340e1,
    -1.228866684490136173410e2,
    -6.485021904942025371773e1,
)
_ATAN_Q = (
    2.485846490142306297962e1,
    1.650270098316988542046e2,
    4.328810604912902668951e2,
    4.853903996359136964868e2,
    1.945506571482613964425e2,
)
_PIO4_LOW = 0.5 * 6.123233995736765886130e-17


@nb.njit(cache=True, inline="always", error_model="numpy")
def angle_from_axis(lateral: float, z: float) -> float:
    """``atan2(lateral, z)`` for ``lateral >= 0``: a ray's angle from +z, branch-free.

    As :func:`tan_quadrant`, a vectorisable replacement of the library call
    (Cephes' atan on the ratio of the smaller to the larger of ``lateral`` and
    ``|z|``, then the octant by selects). 0 for the zero vector.
    """
    az = abs(z)
    big = max(lateral, az)
    a = min(lateral, az) / big if big > 0.0 else 0.0
    mid = a > 0.66
    x = (a - 1.0) / (a + 1.0) if mid else a
    zz = x * x
    p = (((_ATAN_P[0] * zz + _ATAN_P[1]) * zz + _ATAN_P[2]) * zz + _ATAN_P[3]) * zz + _ATAN_P[4]
    q = ((((zz + _ATAN_Q[0]) * zz + _ATAN_Q[1]) * zz + _ATAN_Q[2]) * zz + _ATAN_Q[3]) * zz
    q += _ATAN_Q[4]
    t = x * (zz * p / q) + x
    t = (0.25 * math.pi + (t + _PIO4_LOW)) if mid else t
    t = RIGHT_ANGLE - t if lateral > az else t
    return math.pi - t if z < 0.0 else t


@nb.njit(cache=True, inline="always", error_model="numpy")
def tangent_scale(theta: float, rd: float) -> tuple[float, bool]:
    """``(tan(theta) / rd, theta < 90 deg)``: what scales a distorted point to its perspective point.

    A distorted point ``x_d`` of radius ``rd > 0`` whose ray is ``theta`` off the
    axis has the perspective point ``x_d tan(theta) / rd`` (numba-callable, for
    the compiled inverses; NaN theta is not ok). Branch-free: the scale is
    computed for every theta and is meaningless where not ok.
    """
    return tan_quadrant(theta) / rd, theta < RIGHT_ANGLE
