"""Angular lens models: wide-angle lenses that distort the angle from the axis.

The mathematics is in docs/calibration.md, "Wide-angle lenses".

An angular model writes the distorted normalized radius as ``r_d = theta h(theta)``,
``theta`` the ray's angle from the optical axis (:mod:`calib.projections.angular`),
with ``h`` a piecewise polynomial in ``theta`` whose coefficients are affine in the
parameters, as a radial model's ``f(r)`` is in ``r``. On perspective points
``x = (X/Z, Y/Z)``, ``r = |x| = tan(theta)``, the model is radial:
``x_d = x F(r)`` with ``F(r) = theta h(theta) / r``.

Rays at 90 degrees or more from the axis have no perspective point; the ray
methods (:meth:`~AngularModel.distort_rays`, :meth:`~AngularModel.undistort_rays`)
cover the whole valid field, up to :meth:`~AngularModel.valid_angle`, the first
angle where ``d(theta h)/d theta`` reaches zero (or 180 degrees).

The inverse solves ``theta h(theta) = r_d`` in one variable: in closed form
(a cubic per segment) when h is piecewise quadratic (``piecewise-theta``), by
guarded Newton steps otherwise (``kannala-brandt``), with a did-not-converge mask.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.camera import FloatArray, as_points
from calib.models.base import (
    RADIUS_CAP,
    ParamsLike,
    TabulatedModel,
    first_fold,
    radial_point_jacobian,
)
from calib.models.iterative import DEFAULT_MAX_ITERATIONS, DEFAULT_TOLERANCE, RESIDUAL_FLOOR
from calib.projections import ANGULAR, Projection
from calib.projections.angular import (
    RIGHT_ANGLE,
    angles_of_rays,
    perspective_of_angles,
    rays_of_angles,
    theta_over_radius,
    unit_directions,
)

#: The largest angle from the axis any lens is valid to: a ray straight backwards.
ANGLE_CAP = math.pi


class AngularModel(TabulatedModel):
    """A lens ``r_d = theta h(theta)`` with h a piecewise polynomial in theta (a table in theta).

    ``knots`` are angles (radians); ``coefficients`` those of h in ascending
    powers of theta.
    """

    projection: ClassVar[Projection] = ANGULAR

    def __init__(self, params: ParamsLike | None = None, **options: Any) -> None:
        super().__init__(params, **options)
        self._theta_valid: float | None = None

    # -- h(theta) -------------------------------------------------------------
    def angle_function(self, theta: ArrayLike) -> FloatArray:
        """h(theta): the distorted radius over the angle, ``r_d / theta`` (1 on the axis)."""
        return self._table_at(theta)[0]

    def angle_derivative(self, theta: ArrayLike) -> FloatArray:
        """h'(theta)."""
        return self._table_at(theta)[1]

    def angle_param_jacobian(self, theta: ArrayLike) -> FloatArray:
        """D h(theta) / d params, shape ``theta.shape + (P,)``."""
        return self._table_param_jacobian(theta)

    def distorted_radius(self, theta: ArrayLike) -> FloatArray:
        """``r_d = theta h(theta)``."""
        t = np.asarray(theta, dtype=np.float64)
        return t * self.angle_function(t)

    def radial_function(self, r: ArrayLike) -> FloatArray:
        """The model on perspective radii: ``F(r) = atan(r) h(atan(r)) / r`` (``x_d = x F(r)``)."""
        rr = np.asarray(r, dtype=np.float64)
        return theta_over_radius(rr) * self.angle_function(np.arctan(rr))

    # -- validity -------------------------------------------------------------
    def valid_angle(self) -> float:
        """The first angle (radians) where ``d(theta h)/d theta`` reaches zero, at most 180 deg."""
        if self._theta_valid is None:
            self._theta_valid = first_fold(self._knots, self._coeffs, ANGLE_CAP)
        return self._theta_valid

    def valid_radius(self, r_max: float = math.inf) -> float:
        """The valid field as a perspective radius: ``tan(valid_angle)``, capped below 90 deg."""
        theta = self.valid_angle()
        r = RADIUS_CAP if theta >= RIGHT_ANGLE else min(math.tan(theta), RADIUS_CAP)
        return min(r, r_max)

    # -- geometry -------------------------------------------------------------
    def distort(self, xy: ArrayLike) -> FloatArray:
        pts = as_points(xy)
        r = np.hypot(pts[..., 0], pts[..., 1])
        out: FloatArray = pts * self.radial_function(r)[..., None]
        return out

    def jacobian(self, xy: ArrayLike, params: bool = True) -> tuple[FloatArray, FloatArray | None]:
        pts = as_points(xy)
        x, y = pts[..., 0], pts[..., 1]
        r = np.hypot(x, y)
        theta = np.arctan(r)
        h, dh, _ = self._table_at(theta)
        t_over_r = theta_over_radius(r)
        F = t_over_r * h
        g = h + theta * dh  # d(theta h) / d theta
        with np.errstate(invalid="ignore", divide="ignore"):
            # F'(r) / r = (g / (1 + r^2) - F) / r^2; its r -> 0 limit multiplies x x^T -> 0
            dFr = np.where(r > 1e-6, (g / (1.0 + r * r) - F) / (r * r), 0.0)
        J = radial_point_jacobian(pts, F, dFr)
        if not params:
            return J, None
        dp = t_over_r[..., None] * self.angle_param_jacobian(theta)
        with np.errstate(invalid="ignore"):  # a non-finite point's row stays NaN
            return J, pts[..., :, None] * dp[..., None, :]

    def distort_rays(self, rays: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Distorted normalized points of rays ``(..., 3)``, valid up to :meth:`valid_angle`."""
        v = as_points(rays, "rays", dim=3)
        theta, lateral = angles_of_rays(v)
        _, direction = unit_directions(v[..., :2])
        ok = (lateral > 0) | (v[..., 2] > 0)  # the zero vector has no direction
        ok &= theta <= self.valid_angle()
        rd = self.distorted_radius(np.where(ok, theta, 0.0))
        out = direction * rd[..., None]
        return np.where(ok[..., None], out, np.nan), ok

    def angles_of_distorted(
        self, xy_d: ArrayLike
    ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        """``(theta, direction, valid)`` of distorted normalized points ``(..., 2)``.

        ``theta`` solves ``theta h(theta) = |x_d|`` on ``[0, valid_angle]`` (NaN
        and False where it has no solution there or did not converge).
        """
        pts = as_points(xy_d, "distorted points")
        rd, direction = unit_directions(pts)
        theta, ok = self.solve_angle(rd)
        return theta, direction, ok

    @abstractmethod
    def solve_angle(self, rd: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Theta with ``theta h(theta) = rd`` (any shape), and the mask of solved points."""

    def undistort(self, xy_d: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Perspective points of distorted ones; rays at 90 degrees or beyond are masked."""
        theta, direction, ok = self.angles_of_distorted(xy_d)
        xy, front = perspective_of_angles(np.where(ok, theta, np.nan), direction)
        ok = ok & front
        return np.where(ok[..., None], xy, np.nan), ok

    def undistort_rays(self, xy_d: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Unit rays of distorted points over the whole valid field (beyond 90 degrees too)."""
        theta, direction, ok = self.angles_of_distorted(xy_d)
        rays = rays_of_angles(np.where(ok, theta, np.nan), direction)
        return rays, ok

    def _newton_angle(self, rd: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Guarded Newton on ``theta h(theta) = rd`` within ``[0, valid_angle]``.

        The bracket ``[lo, hi]`` of each point shrinks with every step (the map is
        increasing there), a step leaving it is replaced by bisection, so no
        iterate leaves the valid field; points that do not reach the tolerance in
        the iteration cap are reported as not converged.
        """
        target = np.asarray(rd, dtype=np.float64)
        shape = target.shape
        t = target.reshape(-1)
        theta_max = self.valid_angle()
        rd_max = float(self.distorted_radius(theta_max))
        theta = np.full(t.shape, np.nan)
        done = np.zeros(t.shape, dtype=bool)
        active = np.flatnonzero(np.isfinite(t) & (t >= 0) & (t <= rd_max))
        lo = np.zeros(active.size)
        hi = np.full(active.size, theta_max)
        x = np.minimum(t[active], theta_max)  # r_d = theta is the natural start
        goal = t[active]
        for _ in range(DEFAULT_MAX_ITERATIONS):
            if active.size == 0:
                break
            h, dh, _ = self._table_at(x)
            res = x * h - goal
            g = h + x * dh
            lo = np.where(res < 0, x, lo)
            hi = np.where(res > 0, x, hi)
            with np.errstate(invalid="ignore", divide="ignore"):
                step = res / g
            trial = x - step
            outside = ~((trial > lo) & (trial < hi))
            trial = np.where(outside, 0.5 * (lo + hi), trial)
            floor = RESIDUAL_FLOOR * np.maximum(1.0, goal)
            at_floor = np.abs(res) <= floor
            conv = at_floor | (np.abs(step) <= DEFAULT_TOLERANCE * np.maximum(1.0, x))
            theta[active[conv]] = np.where((at_floor | outside)[conv], x[conv], trial[conv])
            done[active[conv]] = True
            keep = ~conv
            active, x, lo, hi, goal = active[keep], trial[keep], lo[keep], hi[keep], goal[keep]
        return theta.reshape(shape), done.reshape(shape)


class KannalaBrandt(AngularModel):
    """OpenCV's fisheye model (``cv2.fisheye``, ROS ``equidistant``).

    ``r_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``;
    the parameters are OpenCV's ``D = (k1, k2, k3, k4)``. Inverted by guarded Newton
    steps in theta, with a did-not-converge mask.
    """

    id = "kannala-brandt"
    closed_form_inverse = False
    fisheye_expressible = True

    @classmethod
    def param_names_for(cls, **options: Any) -> tuple[str, ...]:
        return ("k1", "k2", "k3", "k4")

    def coefficient_table(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        base = np.zeros((1, 9))
        base[0, 0] = 1.0
        jac = np.zeros((1, 9, 4))
        for p in range(4):
            jac[0, 2 * (p + 1), p] = 1.0  # k_{p+1} theta^{2(p+1)}
        return np.empty(0), base, jac

    def fisheye_coefficients(self) -> FloatArray:
        """OpenCV's fisheye ``D`` ``(4,)``: ``(k1, k2, k3, k4)``."""
        return self.vector

    def solve_angle(self, rd: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        return self._newton_angle(rd)
