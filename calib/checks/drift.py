"""The statistics of a drift check: is a camera still the one its profile describes?

:func:`calib.checks.verify.verify` fits each new view's pose with the profile fixed;
this module judges the residuals against what the profile's own calibration
predicts for its camera, not against a fixed number of pixels.

**The test.** Whitened by the calibration's noise level sigma (the residual
sigma stored with the covariance), a view's residuals of an unchanged camera are
noise plus the effect of the profile's own parameter error delta ~ N(0, Sigma):

    e = r / sigma ~ N(0, M),    M = I + Jt Sigma Jt^T / sigma^2

(``Jt`` the pixel Jacobian by the intrinsics and lens parameters, at the fitted
poses). The poses are free, so the statistic is the generalised least-squares
minimum over them,

    T = min_p (e - Jp p)^T M^-1 (e - Jp p),

a chi-square of ``dof = 2 N - 6 V`` degrees of freedom (N corners, V views) to
first order. sigma itself is an estimate of ``nu`` degrees of freedom (those of
the calibration, ``ParameterCovariance.dof``), so ``T / dof`` is compared with
the F(dof, nu) distribution (chi-square / dof when nu is unknown). M^-1 is
applied through the Woodbury identity, so nothing of size N x N is formed.

**Verdict.** ``fail`` when the p-value is below ``alpha`` (the camera differs
from the profile at confidence 1 - alpha), ``inconclusive`` when it does not
fail but the views are too few or too weak to tell (fewer than
:data:`MIN_VIEWS` views or :data:`MIN_DOF` degrees of freedom, or covering less
than :data:`MIN_COVERAGE` of the region the calibration data covered), else ``pass``.

**The change in pixels.** The parameter change the new views ask for (poses
eliminated, linearised at the profile) is mapped to pixels over the region the
calibration data covered, after the best-fitting rotation (as the projection
uncertainty and the diff are), with its 1 sigma uncertainty (that of the new
views plus the profile's own).

Corners are set aside by the calibration's own rule (:mod:`calib.calibration.outliers`),
because the calibration's sigma was measured on its inliers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
import scipy.stats
from numpy.typing import NDArray

from calib.camera import FloatArray
from calib.checks.uncertainty import (
    covariance_of,
    fit_points,
    pixel_change_gain,
    pixel_parameter_jacobian,
)
from calib.profiles.profile import ParameterCovariance, Profile

#: Default false-alarm probability of the model rule (confidence 1 - alpha).
DEFAULT_ALPHA = 0.001
#: Fewer degrees of freedom than this cannot tell (a handful of corners).
MIN_DOF = 30
#: Share of the calibration's data region the new corners must cover for a pass.
MIN_COVERAGE = 0.5
#: Fewer views than this cannot tell a focus change from a board moved (poses absorb it).
MIN_VIEWS = 3
#: Regions the residuals are reported by: a REGIONS x REGIONS grid of the image.
REGIONS = 3
#: A region "disagrees" when its mean squared whitened residual is this many times
#: the expected one and significant at alpha.
REGION_RATIO = 1.5

DriftVerdict = Literal["pass", "fail", "inconclusive"]
REGION_NAMES = (
    ("top-left", "top", "top-right"),
    ("left", "centre", "right"),
    ("bottom-left", "bottom", "bottom-right"),
)


@dataclass(frozen=True)
class FittedView:
    """What the statistics need of one fitted view (pixels of the profile's size).

    Attributes:
        image_points: ``(N, 2)`` observed corners.
        residuals: ``(N, 2)`` observed minus predicted.
        xy: ``(N, 2)`` undistorted normalized points of the fitted pose.
        pose_jacobian: ``(2N, 6)`` of the residuals by the pose.
        inlier: ``(N,)`` kept by the outlier rule.
    """

    image_points: FloatArray
    residuals: FloatArray
    xy: FloatArray
    pose_jacobian: FloatArray
    inlier: NDArray[np.bool_]


@dataclass(frozen=True)
class DriftTest:
    """The model rule's statistics (see the module docstring).

    Attributes:
        statistic: T / dof, 1 on average for an unchanged camera.
        dof: 2 N - 6 V of the inliers.
        calibration_dof: nu of the calibration's sigma (None: unknown, chi-square used).
        p_value: probability of a statistic at least this large for an unchanged camera.
        alpha: the false-alarm probability the verdict used.
        coverage: share of the calibration's data region the new corners cover.
        verdict: pass / fail / inconclusive.
        reason: why, in words.
        change_px: the estimated change of the projection over the data region,
            ``{median, max, sigma_at_max}`` px (None when it cannot be estimated).
        regions: per image region ``{region, points, rms, ratio, disagrees}``.
    """

    statistic: float
    dof: int
    calibration_dof: int | None
    p_value: float
    alpha: float
    coverage: float
    verdict: DriftVerdict
    reason: str
    change_px: dict[str, Any] | None
    regions: tuple[dict[str, Any], ...]

    def to_dict(self) -> dict[str, Any]:
        """Every field by name."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in vars(self).items()}


def _whitened_jacobians(
    profile: Profile, cov: ParameterCovariance, views: Sequence[FittedView]
) -> tuple[FloatArray, FloatArray, FloatArray, list[slice]]:
    """``(e (2N,), B (2N, m), Jt (2N, M), pose blocks)`` over the inliers.

    B B^T = Jt Sigma Jt^T / sigma^2; Jt in pixels per parameter / sigma.
    """
    sigma = cov.sigma_px
    e, Jt, blocks, start = [], [], [], 0
    for v in views:
        keep = v.inlier
        J, _ = pixel_parameter_jacobian(
            profile.intrinsics, profile.model, v.xy[keep], cov.parameters[-1] == "r2"
        )
        e.append(v.residuals[keep].ravel() / sigma)
        Jt.append(J.reshape(-1, J.shape[-1]) / sigma)
        rows = 2 * int(keep.sum())
        blocks.append(slice(start, start + rows))
        start += rows
    lam, vec = np.linalg.eigh(cov.matrix)
    root = vec[:, lam > 0] * np.sqrt(lam[lam > 0])
    Jt_all = np.concatenate(Jt)
    return np.concatenate(e), Jt_all @ root, Jt_all, blocks


def _statistic(
    e: FloatArray, B: FloatArray, pose_jacobians: Sequence[FloatArray], blocks: list[slice]
) -> float:
    """T = min over the poses of the M^-1 norm of e (Woodbury for M^-1)."""
    inner = np.eye(B.shape[1]) + B.T @ B

    def m_inv(x: FloatArray) -> FloatArray:
        return x - B @ np.linalg.solve(inner, B.T @ x)

    Jp = np.zeros((len(e), 6 * len(blocks)))
    for i, (block, J) in enumerate(zip(blocks, pose_jacobians, strict=True)):
        Jp[block, 6 * i : 6 * i + 6] = J
    We, WJp = m_inv(e), m_inv(Jp)
    g = Jp.T @ We
    H = Jp.T @ WJp
    return float(e @ We - g @ np.linalg.lstsq(H, g, rcond=None)[0])


def _coverage_share(cov: ParameterCovariance, views: Sequence[FittedView]) -> float:
    """Share of the calibration's data-region lattice inside the new corners' hull."""
    lattice = fit_points(cov)
    pts = np.concatenate([v.image_points[v.inlier] for v in views]).astype(np.float32)
    if len(lattice) == 0 or len(pts) < 3:
        return 0.0
    hull = cv2.convexHull(pts)
    inside = [cv2.pointPolygonTest(hull, (float(u), float(v)), False) >= 0 for u, v in lattice]
    return float(np.mean(inside))


def _change(
    profile: Profile,
    cov: ParameterCovariance,
    e: FloatArray,
    Jt: FloatArray,
    pose_jacobians: Sequence[FloatArray],
    blocks: list[slice],
) -> dict[str, Any] | None:
    """The projection change the new views ask for, over the data region (px)."""
    n = Jt.shape[1] - int(cov.parameters[-1] == "r2")  # r2 is not re-estimated
    free = np.flatnonzero(np.diag(cov.matrix)[:n] > 0)  # held parameters stay held
    X = Jt[:, free].copy()
    y = e.copy()
    for block, J in zip(blocks, pose_jacobians, strict=True):  # project out each pose
        q, _ = np.linalg.qr(J)
        X[block] -= q @ (q.T @ X[block])
        y[block] -= q @ (q.T @ y[block])
    scale = np.linalg.norm(X, axis=0)
    if not np.all(scale > 0):
        return None
    Xs = X / scale
    u, s, vt = np.linalg.svd(Xs, full_matrices=False)
    keep = s > 1e-8 * s[0]
    coef = (vt[keep].T / s[keep]) @ (u[:, keep].T @ y)
    cov_new = (vt[keep].T / s[keep] ** 2) @ vt[keep]  # of coef: the residuals are whitened
    delta = np.zeros(len(cov.parameters))
    delta[free] = coef / scale
    C = np.zeros_like(cov.matrix)
    C[np.ix_(free, free)] = cov_new / np.outer(scale, scale)
    C += cov.matrix  # the profile's own parameter error
    pixels = fit_points(cov)
    G = pixel_change_gain(profile, pixels)
    ok = np.isfinite(G).all(axis=(1, 2))
    if not ok.any():
        return None
    G = G[ok]
    moved = np.linalg.norm(G @ delta, axis=1)
    worst = int(np.argmax(moved))
    Cq = G[worst] @ C @ G[worst].T
    # Wald test of "no parameter change": delta^T C^-1 delta ~ chi2(rank C)
    Cf = C[np.ix_(free, free)]
    lam, vec = np.linalg.eigh(Cf)
    ok_dirs = lam > 1e-12 * lam[-1]
    z = vec[:, ok_dirs].T @ delta[free]
    wald = float(np.sum(z**2 / lam[ok_dirs]))
    return {
        "wald": wald,
        "wald_dof": int(ok_dirs.sum()),
        "wald_p": float(scipy.stats.chi2.sf(wald, int(ok_dirs.sum()))),
        "median": float(np.median(moved)),
        "max": float(moved[worst]),
        "sigma_at_max": float(math.sqrt(max(np.linalg.eigvalsh(Cq)[-1], 0.0))),
        "at": [float(x) for x in pixels[ok][worst]],
    }


def _regions(
    profile: Profile, views: Sequence[FittedView], alpha: float
) -> tuple[dict[str, Any], ...]:
    """Residuals by image region: points, RMS (px) and the ratio to the expected."""
    cov = covariance_of(profile)
    pts = np.concatenate([v.image_points[v.inlier] for v in views])
    res = np.concatenate([v.residuals[v.inlier] for v in views])
    n_total = len(pts)
    shrink = max(1.0 - 6 * len(views) / (2 * n_total), 0.0) if n_total else 0.0
    w, h = profile.image_size
    col = np.clip((pts[:, 0] + 0.5) * REGIONS // w, 0, REGIONS - 1).astype(int)
    row = np.clip((pts[:, 1] + 0.5) * REGIONS // h, 0, REGIONS - 1).astype(int)
    out = []
    for i in range(REGIONS):
        for j in range(REGIONS):
            mask = (row == i) & (col == j)
            k = int(mask.sum())
            if not k:
                continue
            sq = float(np.sum(res[mask] ** 2))
            expected = 2 * k * shrink * cov.sigma_px**2
            ratio = sq / expected if expected > 0 else math.inf
            p = float(scipy.stats.chi2.sf(ratio * 2 * k, 2 * k))
            out.append(
                {
                    "region": REGION_NAMES[i][j],
                    "points": k,
                    "rms": math.sqrt(sq / k),
                    "ratio": ratio,
                    "disagrees": bool(ratio > REGION_RATIO and p < alpha),
                }
            )
    return tuple(out)


def drift_test(profile: Profile, views: Sequence[FittedView], alpha: float) -> DriftTest:
    """The model rule on fitted views (pixels of the profile's image size).

    Raises:
        InvalidInputError: the profile has no covariance (its noise level is unknown).
    """
    cov = covariance_of(profile)
    e, B, Jt, blocks = _whitened_jacobians(profile, cov, views)
    pose_jacobians = [
        v.pose_jacobian.reshape(-1, 2, 6)[v.inlier].reshape(-1, 6) / cov.sigma_px for v in views
    ]
    n = sum(int(v.inlier.sum()) for v in views)
    dof = 2 * n - 6 * len(views)
    coverage = _coverage_share(cov, views)
    nu = cov.dof
    if dof <= 0:
        stat, p = math.nan, 1.0
    else:
        stat = _statistic(e, B, pose_jacobians, blocks) / dof
        dist = scipy.stats.chi2(dof) if nu is None else scipy.stats.f(dof, nu)
        p = float(dist.sf(stat * dof) if nu is None else dist.sf(stat))
    confidence = f"{100 * (1 - alpha):g} %"
    verdict: DriftVerdict
    if p < alpha:
        verdict = "fail"
        reason = (
            f"the residuals are {stat:.2f}x what the profile's calibration predicts "
            f"(p = {p:.2g}): this camera differs from its profile at {confidence} confidence"
        )
    elif len(views) < MIN_VIEWS or dof < MIN_DOF or coverage < MIN_COVERAGE:
        verdict = "inconclusive"
        short = [
            f"{len(views)} view(s), need {MIN_VIEWS}" if len(views) < MIN_VIEWS else "",
            f"{dof} degrees of freedom, need {MIN_DOF}" if dof < MIN_DOF else "",
            f"corners over {100 * coverage:.0f} % of the calibration's data region, need "
            f"{100 * MIN_COVERAGE:.0f} %"
            if coverage < MIN_COVERAGE
            else "",
        ]
        reason = (
            "no change found (p = "
            f"{p:.2g}), but the views are too few or too weak to tell: "
            + "; ".join(x for x in short if x)
        )
    else:
        verdict = "pass"
        reason = (
            f"the residuals are {stat:.2f}x what the profile's calibration predicts "
            f"(p = {p:.2g}): consistent with the profile at {confidence} confidence"
        )
    change = _change(profile, cov, e, Jt, pose_jacobians, blocks) if dof > 0 else None
    return DriftTest(
        stat,
        dof,
        nu,
        p,
        alpha,
        coverage,
        verdict,
        reason,
        change,
        _regions(profile, views, alpha),
    )
