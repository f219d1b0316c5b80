"""The difference between two calibrations, in pixels, as ``mrcal-show-projection-diff``.

Two cameras that differ only by a rotation see the world identically, so the
best-fitting rotation between their rays is removed before comparing: every
raw pixel of a grid is unprojected by camera A, rotated into camera B's frame
and projected by B; the difference is the distance from where it started.
The rotation is the least-squares fit (Kabsch, on unit rays) over the region
both calibrations' data cover when both profiles say what that is, otherwise
over every grid pixel where both cameras are valid (docs/conventions.md
"Projection difference").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray, Intrinsics, checked_size, pixel_grid, resized_pixels
from calib.errors import InvalidInputError
from calib.jsonsafe import json_safe
from calib.models import LensModel
from calib.profiles.profile import Profile

#: Fewest rays a rotation is fitted on.
MIN_FIT_POINTS = 3
DEFAULT_GRID = (60, 40)


def _unit_rays(
    K: Intrinsics, model: LensModel, pixels: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The lens's rays of raw pixels over its whole field (90 degrees and beyond too)."""
    return model.undistort_rays(K.normalized_from_pixels(pixels))


def fit_rotation(source: FloatArray, target: FloatArray) -> FloatArray:
    """The rotation R ``(3, 3)`` minimising ``sum ||R source_i - target_i||^2`` (Kabsch).

    Args:
        source: ``(N, 3)`` unit rays, N >= 3 not all on one plane through 0.
        target: ``(N, 3)`` unit rays, likewise (ray i matches ``source``'s ray i).
    """
    H = source.T @ target
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R: FloatArray = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R


@dataclass(frozen=True)
class ProjectionDiff:
    """The pixel difference of two cameras over a grid.

    Attributes:
        size: ``(width, height)`` compared at.
        pixels: ``(R, C, 2)`` grid pixels.
        difference: ``(R, C)`` px; NaN where either camera is not valid.
        rotation: ``(3, 3)`` R_B_A removed before comparing.
        fit_region: ``"coverage"`` (both data regions) or ``"image"``.
        covered: ``(R, C)`` inside both calibrations' data regions (all False when
            a profile does not say).
    """

    size: tuple[int, int]
    pixels: FloatArray
    difference: FloatArray
    rotation: FloatArray
    fit_region: str
    covered: NDArray[np.bool_]

    def stats(self, mask: NDArray[np.bool_] | None = None) -> dict[str, float | None]:
        """``median``, ``p95`` and ``max`` (px) over the valid pixels (of ``mask``)."""
        ok = np.isfinite(self.difference)
        if mask is not None:
            ok &= mask
        values = self.difference[ok]
        if not len(values):
            return {"median": None, "p95": None, "max": None}
        return {
            "median": float(np.median(values)),
            "p95": float(np.percentile(values, 95)),
            "max": float(np.max(values)),
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: stats over the image and over the data region, and the grid."""
        return {
            "size": list(self.size),
            "grid": [int(self.difference.shape[1]), int(self.difference.shape[0])],
            **self.stats(),
            "covered": self.stats(self.covered) if self.covered.any() else None,
            "fit_region": self.fit_region,
            "rotation_deg": float(
                np.degrees(np.arccos(np.clip((np.trace(self.rotation) - 1) / 2, -1, 1)))
            ),
            "pixels": self.pixels.reshape(-1, 2).tolist(),
            "difference": json_safe(self.difference.ravel()),
        }


def projection_diff(
    a: Profile,
    b: Profile,
    size: tuple[int, int] | None = None,
    grid: tuple[int, int] = DEFAULT_GRID,
) -> ProjectionDiff:
    """How differently two calibrations project, after the best-fitting rotation.

    Args:
        a: the first of the two profiles (e.g. two versions of one camera).
        b: the second profile.
        size: ``(width, height)`` to compare at; default a's image size (each
            profile's intrinsics follow :meth:`Profile.intrinsics_for`).
        grid: ``(columns, rows)`` of the pixel grid, each >= 2.

    Returns:
        A :class:`ProjectionDiff`.

    Raises:
        InvalidInputError: a bad size, or fewer than 3 pixels valid in both cameras.
        InvalidParameterError: a bad grid.

    Example:
        >>> from calib.simulate import virtual_camera
        >>> from calib.profiles.profile import Profile
        >>> cam = virtual_camera(1)
        >>> p = Profile(cam.intrinsics, cam.model, cam.image_size)
        >>> projection_diff(p, p).stats()["max"] < 1e-9
        True
    """
    w, h = checked_size(a.image_size if size is None else size)
    Ka, Kb = a.intrinsics_for(w, h), b.intrinsics_for(w, h)
    pixels = pixel_grid((w, h), grid[0], grid[1])
    flat = pixels.reshape(-1, 2)
    va, ok_a = _unit_rays(Ka, a.model, flat)
    vb, ok_b = _unit_rays(Kb, b.model, flat)
    both = ok_a & ok_b
    covered = np.zeros(len(flat), dtype=bool)
    ca, cb = a.covariance, b.covariance
    if ca is not None and cb is not None:
        covered = ca.covers(resized_pixels(flat, (a.width / w, a.height / h))) & cb.covers(
            resized_pixels(flat, (b.width / w, b.height / h))
        )
    fit = both & covered
    region = "coverage"
    if fit.sum() < MIN_FIT_POINTS:
        fit, region = both, "image"
    if fit.sum() < MIN_FIT_POINTS:
        raise InvalidInputError(
            f"fewer than {MIN_FIT_POINTS} grid pixels are valid in both cameras: "
            "they cannot be compared"
        )
    R = fit_rotation(va[fit], vb[fit])
    diff = np.full(len(flat), np.nan)
    xy_d, inside = b.model.distort_rays(va[both] @ R.T)  # NaN beyond b's valid field
    q = Kb.pixels_from_normalized(xy_d)
    d = np.linalg.norm(q - flat[both], axis=1)
    diff[both] = np.where(inside, d, np.nan)
    shape = pixels.shape[:2]
    return ProjectionDiff(
        (int(w), int(h)), pixels, diff.reshape(shape), R, region, covered.reshape(shape)
    )
