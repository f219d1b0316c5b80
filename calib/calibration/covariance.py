"""The refinement's covariance: ``sigma^2 (J^T J)^-1`` of the shared parameters, poses marginalised.

``J^T J`` has the arrow shape of bundle adjustment; the change of variables ``x = T z``
(:class:`Whitening`, built by :meth:`calib.calibration.refine.Refinement.whitening`) makes
it the identity, and the shared block of its inverse is the inverse Schur complement,
so only small matrices are inverted, at a cost linear in the views.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.calibration.refine import MIN_RCOND, Refinement
from calib.camera import FloatArray
from calib.errors import CalibrationError
from calib.profiles.profile import INTRINSIC_NAMES, ParameterCovariance, coverage_hull


@dataclass(frozen=True)
class Covariance:
    """The refinement's covariance and how well the data determines it.

    Attributes:
        parameters: ``sigma^2 (J^T J)^-1`` of alpha, gamma, beta, u0, v0, the
            distortion parameters and (models tracking it) r2, poses
            marginalised (fixed parameters have zero rows), with the noise
            ``sigma_px`` from the inlier residuals and the convex hull of the corners.
        inflation: the largest variance inflation ``1 / (1 - R^2)`` among the free
            shared parameters (how nearly one is a combination of the others).
    """

    parameters: ParameterCovariance
    inflation: float

    @property
    def std(self) -> dict[str, float]:
        """Standard deviations of the intrinsics and distortion parameters (r2 left out)."""
        cov = self.parameters
        return {
            n: float(math.sqrt(max(v, 0.0)))
            for n, v in zip(cov.parameters, np.diag(cov.matrix), strict=True)
            if n != "r2"
        }


def covariance(problem: Refinement, x: FloatArray, J: float) -> Covariance:
    """The :class:`Covariance` at the solution x with inlier residual J.

    ``J^T J`` has the arrow shape of :meth:`Refinement.whitening`, whose shared
    block of the inverse is the inverse Schur complement ``S^-1 = T_ss T_ss^T``:
    only small matrices are inverted, at a cost linear in the views.
    sigma^2 = J / (2 N - n_params) is the residual variance per coordinate, N
    the inliers. For models whose r2 follows the data, r2 is a function of the
    pose of the view holding the farthest point, which is in the shared block:
    its row of the covariance is that pose's, through the gradient of r2.

    Raises:
        CalibrationError: J^T J (nearly) singular: the parameters are not determined.
    """
    white = problem.whitening(x)
    cov = white.T_global @ white.T_global.T
    # cov_ii * H_ii is the variance inflation 1 / (1 - R^2) of parameter i: how
    # nearly its column of J is a combination of the others.
    inflation = float(np.max(np.diag(cov) * white.hessian_diagonal))
    if not (np.isfinite(inflation) and inflation < 1.0 / MIN_RCOND):
        raise CalibrationError(
            "degenerate poses: the intrinsic and distortion parameters are not determined "
            f"by these views (variance inflation {inflation:.3g})"
        )
    dof = 2 * problem.n_inliers - problem.n_params
    sigma2 = J / dof if dof > 0 else math.nan
    ng = problem.n_global
    names: tuple[str, ...] = (*INTRINSIC_NAMES, *problem.cls.param_names_for(**problem.options))
    G = np.zeros((problem.n_full, len(cov)))  # shared block -> full parameters
    G[:, :ng] = problem.expand
    if white.shared_view is not None:
        view, grad = problem.r2_gradient(x)
        if view != white.shared_view:  # pragma: no cover - same x, same farthest point
            raise CalibrationError("internal: r2's view moved between two evaluations")
        names = (*names, "r2")
        G = np.vstack([G, np.concatenate([np.zeros(ng), grad])])
    # the region the data cover: the inliers' hull (a rejected corner is not data)
    kept = problem.data.image_points[problem.weights > 0]
    parameters = ParameterCovariance(
        names, sigma2 * (G @ cov @ G.T), math.sqrt(sigma2), coverage_hull(kept), dof
    )
    return Covariance(parameters, inflation)
