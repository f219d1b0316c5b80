"""Projection uncertainty at infinity: how far a raw pixel's ray can be trusted, in pixels.

The refinement's covariance of the intrinsics and lens parameters (poses
marginalised, scaled by the residual variance; stored in the profile as
:class:`~calib.profiles.profile.ParameterCovariance`) is propagated, to first order, to
the ray each raw pixel unprojects to. A perturbed camera that differs from the
nominal one only by a rotation sees the world identically (for points at
infinity), so, as in mrcal, the best-fitting rotation between the perturbed
and the nominal rays is removed first; it is fitted over the region the data
covers (the convex hull of the observed corners). What remains, projected back
to pixels, has a 2x2 covariance per pixel; the reported figure is the 1 sigma
spread in its worst direction (the square root of its largest eigenvalue).

The mathematics, the choice of fit region and its approximations are in
docs/conventions.md ("Projection uncertainty").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.calibration.results import CalibrationResult, ModelComparison
from calib.camera import (
    FloatArray,
    Intrinsics,
    as_points,
    checked_size,
    pixel_grid,
    resized_pixels,
)
from calib.checks.diff import projection_diff
from calib.errors import InvalidInputError
from calib.jsonsafe import json_safe
from calib.models import LensModel
from calib.profiles.profile import ParameterCovariance, Profile

#: What the projection uncertainty covers and what it does not (shown wherever it is).
COVERS = (
    "noise only: the spread of the fitted parameters that the corners' noise (sigma from the "
    "residuals) gives, to first order. It does not cover the model's own error (a lens model "
    "that differs from the real lens: compare the candidate models, or calibrate halves), a "
    "board that is not flat or not as specified, or a camera that changed since. Outside the "
    "region the calibration data covered it is extrapolated."
)
#: The rotation is fitted on a FIT_GRID x FIT_GRID grid over the coverage's
#: bounding box, the points inside the coverage kept (a few hundred rays: the fit
#: is a 3x3 solve, and denser grids change the result by < 1e-3 relative).
FIT_GRID = 24
#: Relative step of the forward difference d pixel / d r2 (as the refinement's).
R2_STEP = 1e-7
#: Points per chunk of the per-pixel products (bounds the memory of a dense grid).
CHUNK = 65536


def covariance_of(profile: Profile) -> ParameterCovariance:
    """The profile's parameter covariance.

    Raises:
        InvalidInputError: the profile carries none (written before uncertainty was
            stored, or imported from OpenCV/ROS YAML): recalibrate to get it.
    """
    cov = profile.covariance
    if cov is None:
        raise InvalidInputError(
            "this profile has no parameter covariance, so its projection uncertainty is "
            "unknown: it was written before covariances were stored or imported from "
            "YAML; recalibrate to get one"
        )
    mismatch = cov.matches(profile.model)
    if mismatch is not None:
        raise InvalidInputError(mismatch)
    return cov


def pixel_parameter_jacobian(
    intrinsics: Intrinsics, model: LensModel, xy: FloatArray, with_r2: bool = False
) -> tuple[FloatArray, FloatArray]:
    """Derivatives of a pixel at fixed undistorted normalized points ``xy`` ``(N, 2)``.

    Returns:
        ``(d_params (N, 2, M), d_xy (N, 2, 2))``: by ``alpha, gamma, beta, u0,
        v0``, the model's parameters (and ``r2`` if ``with_r2``), and by the
        point. The r2 column is a forward difference of relative step
        :data:`R2_STEP`.
    """
    d_point, d_dist = model.jacobian(xy, params=True)
    if d_dist is None:  # pragma: no cover - every model returns it when asked
        raise InvalidInputError(f"model {model.id!r} gave no parameter Jacobian")
    xd = model.distort(xy)
    a, g, b = intrinsics.alpha, intrinsics.gamma, intrinsics.beta
    A2 = np.array([[a, g], [0.0, b]])
    n, p = len(xy), d_dist.shape[-1]
    J = np.zeros((n, 2, 5 + p + int(with_r2)))
    J[:, 0, 0] = xd[:, 0]
    J[:, 0, 1] = xd[:, 1]
    J[:, 1, 2] = xd[:, 1]
    J[:, 0, 3] = 1.0
    J[:, 1, 4] = 1.0
    J[:, :, 5 : 5 + p] = np.einsum("ij,njp->nip", A2, d_dist)
    if with_r2:
        r2 = float(model.options["r2"])
        h = R2_STEP * r2
        plus = model.with_params(model.vector, r2=r2 + h).distort(xy)
        J[:, :, -1] = (plus - xd) @ A2.T / h
    return J, np.einsum("ij,njk->nik", A2, d_point)


@dataclass(frozen=True)
class _Rays:
    """The pixels that have a ray (``valid`` of the input), with their derivatives.

    Unit rays ``v (N, 3)``, the pixel Jacobian at fixed ray ``J (N, 2, M)``,
    ``dq/dv (N, 2, 3)`` and, when asked, the rays' derivatives by the parameters
    at fixed pixel ``dv (N, 3, M)``.
    """

    v: FloatArray
    J: FloatArray
    dq_dv: FloatArray
    dv: FloatArray | None
    valid: NDArray[np.bool_]


def _rays(
    profile: Profile, cov: ParameterCovariance, pixels: FloatArray, with_dv: bool = False
) -> _Rays:
    K, model = profile.intrinsics, profile.model
    xy, ok = model.undistort(K.normalized_from_pixels(pixels))
    x = xy[ok]
    J, Dq = pixel_parameter_jacobian(K, model, x, cov.parameters[-1] == "r2")
    w = np.concatenate([x, np.ones((len(x), 1))], axis=1)
    norm = np.linalg.norm(w, axis=1)
    unit = w / norm[:, None]
    # d (x, y) / d v for x = v_x / v_z, y = v_y / v_z
    vz = unit[:, 2]
    dxy_dv = np.zeros((len(x), 2, 3))
    dxy_dv[:, 0, 0] = dxy_dv[:, 1, 1] = 1.0 / vz
    dxy_dv[:, :, 2] = -unit[:, :2] / vz[:, None] ** 2
    dv = None
    if with_dv:
        # Unprojecting a fixed pixel: q(xy, theta) = const, so dxy/dtheta = -Dq^-1 J;
        # d (w / |w|) / d xy = (I - v v^T)[:, :2] / |w|.
        dxy = -np.linalg.solve(Dq, J)
        dv_dxy = (np.eye(3)[None, :, :2] - unit[:, :, None] * unit[:, None, :2]) / norm[
            :, None, None
        ]
        dv = dv_dxy @ dxy
    return _Rays(unit, J, Dq @ dxy_dv, dv, ok)


def _cross_matrices(v: FloatArray) -> FloatArray:
    """``[v]x`` ``(N, 3, 3)``, with ``[v]x w = v x w``."""
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -v[:, 2], v[:, 1]
    out[:, 1, 0], out[:, 1, 2] = v[:, 2], -v[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -v[:, 1], v[:, 0]
    return out


def fit_points(cov: ParameterCovariance, grid: int = FIT_GRID) -> FloatArray:
    """The pixels ``(K, 2)`` the compensating rotation is fitted over.

    Of a ``grid x grid`` lattice over the coverage's bounding box, those inside the
    coverage.
    """
    lo, hi = cov.coverage.min(axis=0), cov.coverage.max(axis=0)
    u, v = np.linspace(lo[0], hi[0], grid), np.linspace(lo[1], hi[1], grid)
    pts = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    return pts[cov.covers(pts)]


def _rotation_gain(profile: Profile, cov: ParameterCovariance) -> FloatArray:
    """``(3, M)`` gain of the compensating rotation ``omega = gain @ delta``.

    For a parameter perturbation delta, omega is the least-squares fit of
    ``dv delta + omega x v ~ 0`` over :func:`fit_points`.

    Raises:
        InvalidInputError: too few of the fit points unproject (a coverage outside
            the lens's valid region).
    """
    rays = _rays(profile, cov, fit_points(cov), with_dv=True)
    v, dv = rays.v, rays.dv
    if len(v) < 3 or dv is None:
        raise InvalidInputError(
            "fewer than 3 pixels of the profile's coverage unproject: cannot fit the "
            "compensating rotation"
        )
    X = _cross_matrices(v)  # omega x v = -[v]x omega
    H = np.einsum("nji,njk->ik", X, X)
    rhs = np.einsum("nji,njm->im", X, dv)
    gain: FloatArray = np.linalg.solve(H, rhs)
    return gain


def _check_size(profile: Profile, size: tuple[int, int] | None) -> tuple[float, float]:
    if size is None:
        return 1.0, 1.0
    w, h = checked_size(size)
    return w / profile.width, h / profile.height


def projection_covariance(
    profile: Profile, pixels: ArrayLike, size: tuple[int, int] | None = None
) -> FloatArray:
    """The 2x2 covariance (px^2) of each raw pixel's projection at infinity.

    Args:
        profile: a profile with a :class:`~calib.profiles.profile.ParameterCovariance`.
        pixels: raw pixels ``(..., 2)``.
        size: ``(width, height)`` the pixels belong to when the images are resized
            from the profile's size (as :meth:`Profile.intrinsics_for`).

    Returns:
        ``(..., 2, 2)``; NaN where a pixel has no ray (beyond the valid radius).

    Raises:
        InvalidInputError: the profile has no covariance, or a bad size.
    """
    cov = covariance_of(profile)
    sx, sy = _check_size(profile, size)
    pts = as_points(pixels, "pixels")
    flat = pts.reshape(-1, 2)
    native = resized_pixels(flat, (1.0 / sx, 1.0 / sy))
    gain = _rotation_gain(profile, cov)
    out = np.full((len(flat), 2, 2), np.nan)
    S = np.diag([sx, sy])
    for start in range(0, len(flat), CHUNK):
        G, valid = _change_gain(profile, cov, native[start : start + CHUNK], gain)
        G = S @ G  # (N, 2, M): pixels of the requested size
        chunk = out[start : start + CHUNK]
        chunk[valid] = (G @ cov.matrix) @ G.transpose(0, 2, 1)
    return out.reshape(*pts.shape[:-1], 2, 2)


def _change_gain(
    profile: Profile, cov: ParameterCovariance, pixels: FloatArray, gain: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """``(G (K, 2, M), valid (N,))``: G of the pixels that have a ray (step 3 of the docs)."""
    rays = _rays(profile, cov, pixels)
    # pixel change for delta: -J delta + dq/dv (omega x v) = -(J + dq/dv [v]x gain) delta
    G: FloatArray = rays.J + (rays.dq_dv @ _cross_matrices(rays.v)) @ gain
    return G, rays.valid


def pixel_change_gain(profile: Profile, pixels: ArrayLike) -> FloatArray:
    """``(N, 2, M)`` pixel change at infinity per parameter change, rotation removed.

    The matrix G of docs/conventions.md ("Projection uncertainty", step 3) for raw
    pixels ``(N, 2)`` of the profile's size, over the parameters of its covariance;
    NaN rows where a pixel has no ray. ``G @ delta`` is how far a parameter change
    delta moves the pixel's projection after the best-fitting rotation.

    Raises:
        InvalidInputError: the profile has no covariance.
    """
    cov = covariance_of(profile)
    flat = as_points(pixels, "pixels").reshape(-1, 2)
    G, valid = _change_gain(profile, cov, flat, _rotation_gain(profile, cov))
    out = np.full((len(flat), 2, len(cov.parameters)), np.nan)
    out[valid] = G
    return out


def projection_uncertainty(
    profile: Profile, pixels: ArrayLike, size: tuple[int, int] | None = None
) -> FloatArray:
    """1 sigma projection uncertainty at infinity of raw pixels, worst direction, in px.

    The square root of the largest eigenvalue of :func:`projection_covariance`.

    Args:
        profile: a profile with a :class:`~calib.profiles.profile.ParameterCovariance`.
        pixels: raw pixels ``(..., 2)``.
        size: as for :func:`projection_covariance`.

    Returns:
        ``(...)`` px; NaN where a pixel has no ray.

    Raises:
        InvalidInputError: the profile has no covariance, or a bad size.

    Example:
        >>> from calib.simulate import virtual_camera
        >>> from calib.calibration.calibrate import calibrate
        >>> import numpy as np
        >>> cam = virtual_camera(1)
        >>> fit = calibrate(cam.views(0.5, np.random.default_rng(0)), cam.image_size, "r2r4")
        >>> float(projection_uncertainty(fit.to_profile(), [[110.0, 110.0]])[0]) < 0.5
        True
    """
    C = projection_covariance(profile, pixels, size)
    a, b, c = C[..., 0, 0], C[..., 0, 1], C[..., 1, 1]
    # the larger eigenvalue of [[a, b], [b, c]]
    largest = 0.5 * (a + c) + np.hypot(0.5 * (a - c), b)
    out: FloatArray = np.sqrt(np.maximum(largest, 0.0))
    return out


@dataclass(frozen=True)
class UncertaintyGrid:
    """Projection uncertainty on a grid of raw pixels.

    Attributes:
        size: ``(width, height)`` of the image.
        pixels: ``(R, C, 2)`` the grid's pixels.
        sigma: ``(R, C)`` 1 sigma worst-direction uncertainty, px (NaN: no ray).
        covered: ``(R, C)`` inside the region the calibration data covers.
    """

    size: tuple[int, int]
    pixels: FloatArray
    sigma: FloatArray
    covered: NDArray[np.bool_]

    def summary(self) -> dict[str, float | None]:
        """Median and max of sigma over the data region and over the whole image (px)."""

        def stats(mask: NDArray[np.bool_]) -> tuple[float | None, float | None]:
            values = self.sigma[mask & np.isfinite(self.sigma)]
            if not len(values):
                return None, None
            return float(np.median(values)), float(np.max(values))

        cov_med, cov_max = stats(self.covered)
        all_med, all_max = stats(np.ones_like(self.covered))
        return {
            "median_covered": cov_med,
            "max_covered": cov_max,
            "median": all_med,
            "max": all_max,
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``pixels`` and ``sigma`` flat, row by row (None for no ray).

        ``extrapolated`` marks the pixels with a value outside the data region;
        ``covers`` says what the figure covers (:data:`COVERS`).
        """
        sigma = json_safe(self.sigma.ravel().astype(np.float64))
        extrapolated = np.isfinite(self.sigma) & ~self.covered
        return {
            "size": list(self.size),
            "grid": [int(self.sigma.shape[1]), int(self.sigma.shape[0])],
            "pixels": self.pixels.reshape(-1, 2).tolist(),
            "sigma": sigma,
            "covered": self.covered.ravel().tolist(),
            "extrapolated": extrapolated.ravel().tolist(),
            "covers": COVERS,
            **self.summary(),
        }


def uncertainty_grid(
    profile: Profile, grid: tuple[int, int] = (64, 36), size: tuple[int, int] | None = None
) -> UncertaintyGrid:
    """Projection uncertainty over a ``columns x rows`` grid spanning the image.

    Args:
        profile: a profile with a covariance.
        grid: ``(columns, rows)``, each >= 2.
        size: image ``(width, height)``; default the profile's.

    Raises:
        InvalidInputError: no covariance, bad size.
        InvalidParameterError: bad grid.
    """
    cov = covariance_of(profile)
    sx, sy = _check_size(profile, size)
    full = size or profile.image_size
    pixels = pixel_grid(full, grid[0], grid[1])
    sigma = projection_uncertainty(profile, pixels, size)
    native = resized_pixels(pixels, (1.0 / sx, 1.0 / sy))
    return UncertaintyGrid((int(full[0]), int(full[1])), pixels, sigma, cov.covers(native))


#: What the model error says when no candidate model was fitted beside the chosen one.
MODEL_ERROR_UNMEASURED = "not measured (no candidate fits)"
#: A candidate model fits the data when its GAIC is within this many noise variances
#: (``eps2`` of the selection) of the best one's; measured in docs/trust.md.
MODEL_SUPPORT = 10.0


@dataclass(frozen=True)
class ModelError:
    """The model's own error as far as the data can tell, beside the noise-only uncertainty.

    The candidate models that fit the same data (:func:`candidate_profiles`: the
    other usable fits of a ``model="all"`` comparison the data support) are each compared with the chosen fit by
    :func:`calib.checks.diff.projection_diff` (after the best-fitting rotation,
    over the region both data cover); per grid pixel of that region the largest
    difference to any candidate is taken, and its median, p95 and max are the
    figures. They do not bound the error (the candidates may share a bias) but
    measure it where the data can: on the simulator the chosen fit's true error
    is of their order (docs/trust.md).

    Attributes:
        candidates: each candidate's largest difference from the chosen fit, px.
        median: of the per-pixel largest difference, px (None: not measured).
        p95: likewise.
        max: likewise; the figure 7 of the report names.
        worst: the candidate of ``max`` ("" when not measured).
        region: ``"data region"``, or ``"image"`` when the profiles say none.
    """

    candidates: dict[str, float]
    median: float | None = None
    p95: float | None = None
    max: float | None = None
    worst: str = ""
    region: str = "data region"

    @property
    def measured(self) -> bool:
        return self.max is not None

    def text(self) -> str:
        """The figures in words (:data:`MODEL_ERROR_UNMEASURED` without candidates)."""
        if self.median is None or self.p95 is None or self.max is None:
            return MODEL_ERROR_UNMEASURED
        n = len(self.candidates)
        which = (
            "the other candidate model that fits"
            if n == 1
            else f"the {n} other candidate models that fit"
        )
        return (
            f"{which} these data {'disagrees' if n == 1 else 'disagree'} "
            f"with the chosen fit by median {self.median:.3g} px, p95 {self.p95:.3g} px, "
            f"max {self.max:.3g} px ({self.worst}) over the {self.region}, after the "
            "best-fitting rotation"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "measured": self.measured,
            "method": "candidates" if self.measured else None,
            "median": self.median,
            "p95": self.p95,
            "max": self.max,
            "worst": self.worst or None,
            "region": self.region if self.measured else None,
            "candidates": dict(self.candidates),
            "text": self.text(),
        }


def model_error(
    profile: Profile,
    candidates: dict[str, Profile],
    size: tuple[int, int] | None = None,
) -> ModelError:
    """The :class:`ModelError` of ``profile`` against the candidate fits of the same data.

    Args:
        profile: the chosen fit's profile.
        candidates: the other usable fits (name to profile); empty: not measured.
        size: ``(width, height)`` to compare at; default the profile's.
    """
    per_candidate: dict[str, float] = {}
    envelope: FloatArray | None = None
    owner: NDArray[np.int64] | None = None
    region = "data region"
    diffs = [(name, projection_diff(profile, other, size)) for name, other in candidates.items()]
    if diffs and not all(d.covered.any() for _, d in diffs):
        region = "image"  # a profile without its data region: compared over the image
    for i, (name, d) in enumerate(diffs):
        mask = d.covered if region == "data region" else np.ones_like(d.covered)
        values = np.where(mask & np.isfinite(d.difference), d.difference, np.nan)
        if not np.isfinite(values).any():
            continue
        per_candidate[name] = float(np.nanmax(values))
        if envelope is None or owner is None:
            envelope, owner = values, np.full(values.shape, i)
            continue
        larger = np.nan_to_num(values, nan=-1.0) > np.nan_to_num(envelope, nan=-1.0)
        envelope, owner = np.where(larger, values, envelope), np.where(larger, i, owner)
    if envelope is None or owner is None:
        return ModelError({})
    finite = np.isfinite(envelope)
    at = np.unravel_index(int(np.nanargmax(envelope)), envelope.shape)
    return ModelError(
        per_candidate,
        float(np.median(envelope[finite])),
        float(np.percentile(envelope[finite], 95)),
        float(envelope[at]),
        diffs[int(owner[at])][0],
        region,
    )


def candidate_profiles(
    profile: Profile, result: CalibrationResult | ModelComparison | None
) -> dict[str, Profile]:
    """The candidate models that fit the same data as ``profile``, by name.

    ``result`` is what the calibration returned: a
    :class:`~calib.calibration.results.ModelComparison` has candidates, a single
    fit or None has none. A candidate is a usable fit of the comparison whose GAIC
    (over the corners every fit kept) is within :data:`MODEL_SUPPORT` noise
    variances of the best usable one's (a model the data reject is no measure of
    the error of one they accept), other than the fit ``profile`` was made from
    (the one with its model, parameters and intrinsics).
    """
    if not isinstance(result, ModelComparison):
        return {}
    scores = result.selection.get("scores", {})
    eps2 = float(result.selection.get("eps2") or 0.0)
    gaic = {
        name: float(scores[name]["gaic"])
        for name, fit in result.fits.items()
        if fit.usable and name in scores
    }
    if not gaic or not eps2 > 0:
        return {}
    best = min(gaic.values())
    model = profile.model.to_dict()
    return {
        name: result.fits[name].to_profile()
        for name, value in gaic.items()
        if value - best <= MODEL_SUPPORT * eps2
        and not (
            result.fits[name].model.to_dict() == model
            and result.fits[name].intrinsics == profile.intrinsics
        )
    }
