"""The two single-polynomial radial models the piecewise one is compared with."""

from __future__ import annotations

from typing import Any

import numpy as np

from calib.camera import FloatArray
from calib.models.base import RadialModel


class _TwoCoefficients(RadialModel):
    """A polynomial f(r) of two coefficients ``k1``, ``k2``, both zero at the start (no distortion)."""

    @classmethod
    def param_names_for(cls, **options: Any) -> tuple[str, ...]:
        return ("k1", "k2")


class R2R4(_TwoCoefficients):
    """``f(r) = 1 + k1 r^2 + k2 r^4`` (seed eq. 2); OpenCV's (k1, k2, 0, 0, 0).

    No closed-form inverse (a quintic in r): ``undistort`` uses the generic
    damped-Newton solver and reports where it did not converge.
    """

    id = "r2r4"
    closed_form_inverse = False
    opencv_expressible = True

    def opencv_coefficients(self) -> FloatArray:
        k1, k2 = self._vector
        return np.array([k1, k2, 0.0, 0.0, 0.0])

    def coefficient_table(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        base = np.array([[1.0, 0.0, 0.0, 0.0, 0.0]])
        jac = np.zeros((1, 5, 2))
        jac[0, 2, 0] = 1.0  # k1 r^2
        jac[0, 4, 1] = 1.0  # k2 r^4
        return np.empty(0), base, jac


class R1R2(_TwoCoefficients):
    """``f(r) = 1 + k1 r + k2 r^2`` (seed eq. 4): a cubic in r, inverted in closed form."""

    id = "r1r2"
    closed_form_inverse = True

    def coefficient_table(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        base = np.array([[1.0, 0.0, 0.0]])
        jac = np.zeros((1, 3, 2))
        jac[0, 1, 0] = 1.0
        jac[0, 2, 1] = 1.0
        return np.empty(0), base, jac
