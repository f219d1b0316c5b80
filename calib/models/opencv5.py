"""OpenCV's five-coefficient model ``(k1, k2, p1, p2, k3)``, the baseline users know.

    x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y

Its radial part is a :class:`RadialModel`; the valid radius is that of the
radial part (the tangential terms are a small, bounded addition). The inverse
is the generic iterative one.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calib.camera import FloatArray, as_points
from calib.models.base import RadialModel


class OpenCV5(RadialModel):
    """OpenCV's ``(k1, k2, p1, p2, k3)`` model (the module docstring has the formula)."""

    id = "opencv5"
    closed_form_inverse = False
    purely_radial = False
    opencv_expressible = True

    def opencv_coefficients(self) -> FloatArray:
        return self.vector

    @classmethod
    def param_names_for(cls, **options: Any) -> tuple[str, ...]:
        return ("k1", "k2", "p1", "p2", "k3")

    def coefficient_table(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        base = np.zeros((1, 7))
        base[0, 0] = 1.0
        jac = np.zeros((1, 7, 5))
        jac[0, 2, 0] = 1.0  # k1 r^2
        jac[0, 4, 1] = 1.0  # k2 r^4
        jac[0, 6, 4] = 1.0  # k3 r^6
        return np.empty(0), base, jac

    @property
    def tangential(self) -> tuple[float, float]:
        return float(self._vector[2]), float(self._vector[3])

    def distort(self, xy: ArrayLike) -> FloatArray:
        pts = as_points(xy)
        out = super().distort(pts)
        p1, p2 = self.tangential
        x, y = pts[..., 0], pts[..., 1]
        r2 = x * x + y * y
        out[..., 0] += 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        out[..., 1] += p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return out

    def jacobian(self, xy: ArrayLike, params: bool = True) -> tuple[FloatArray, FloatArray | None]:
        pts = as_points(xy)
        J, dp = super().jacobian(pts, params)
        p1, p2 = self.tangential
        x, y = pts[..., 0], pts[..., 1]
        J[..., 0, 0] += 2.0 * p1 * y + 6.0 * p2 * x
        J[..., 0, 1] += 2.0 * p1 * x + 2.0 * p2 * y
        J[..., 1, 0] += 2.0 * p1 * x + 2.0 * p2 * y
        J[..., 1, 1] += 6.0 * p1 * y + 2.0 * p2 * x
        if dp is not None:
            r2 = x * x + y * y
            dp[..., 0, 2] = 2.0 * x * y
            dp[..., 1, 2] = r2 + 2.0 * y * y
            dp[..., 0, 3] = r2 + 2.0 * x * x
            dp[..., 1, 3] = 2.0 * x * y
        return J, dp
