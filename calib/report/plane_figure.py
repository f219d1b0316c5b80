"""The report's figures of the camera's measuring planes: each plane's metric view.

Per plane (:class:`calib.planes.Plane`), a top view of the extent its target covered
in the plane's own frame (mm), the target's points on it and, when the profile has a
covariance, the 1 sigma of a measured point over that extent
(:func:`calib.planes.pixels_to_plane`, the profile's and the pose's spread, in its
worst direction); beside it, where that extent lies in the image. The caption gives
the pose (distance, tilt), the view's RMS and the mm per pixel at the image centre.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray
from calib.planes import Plane, mm_per_pixel, pixels_to_plane, plane_to_pixels
from calib.planes.measure import COVERS
from calib.profiles.profile import Profile
from calib.report.axes import colour_bar, image_axes, new_figure, png_bytes
from calib.report.context import Context
from calib.report.document import Figure
from calib.report.html import PLANE_KEY

#: Grid columns of the sigma map over a plane's extent (rows follow its aspect).
SIGMA_COLUMNS = 48

#: Said instead of the sigma map when the profile has no covariance.
NO_COVARIANCE = "no covariance: recalibrate for mm sigma"


@dataclass(frozen=True)
class PlaneSigma:
    """The 1 sigma of a measured point over a plane's extent, on a grid.

    Attributes:
        x: ``(C,)`` mm, the grid's columns (the extent's X0 to X1).
        y: ``(R,)`` mm, the grid's rows (Y0 to Y1).
        pixels: ``(R, C, 2)`` the raw pixels of the grid's plane points.
        sigma: ``(R, C)`` mm, the 1 sigma in the worst direction (the square root of the
            largest eigenvalue of :attr:`calib.planes.PlanePoints.covariance` of the
            pixels); NaN where the plane point does not project.
    """

    x: FloatArray
    y: FloatArray
    pixels: FloatArray
    sigma: FloatArray

    @property
    def valid(self) -> NDArray[np.bool_]:
        return np.isfinite(self.sigma)


def plane_sigma(profile: Profile, plane: Plane, columns: int = SIGMA_COLUMNS) -> PlaneSigma:
    """The 1 sigma (mm) of a point measured by :func:`calib.planes.pixels_to_plane` over the extent.

    The grid's plane points (the extent's corners included) are projected to raw pixels
    and measured back with the default sources (the profile's and the pose's spread).

    Raises:
        InvalidInputError: the profile has no covariance, or the plane is of another size.
    """
    x0, y0, x1, y1 = plane.extent
    rows = max(2, round(columns * (y1 - y0) / max(x1 - x0, 1e-12)))
    x, y = np.linspace(x0, x1, columns), np.linspace(y0, y1, rows)
    grid = np.stack(np.meshgrid(x, y), axis=-1)
    projected = plane_to_pixels(profile, plane, grid, sources=())
    sigma = np.full(grid.shape[:-1], np.nan)
    if projected.valid.any():
        measured = pixels_to_plane(profile, plane, projected.points[projected.valid])
        assert measured.covariance is not None  # the default sources give one
        worst = np.sqrt(np.maximum(np.linalg.eigvalsh(measured.covariance)[..., -1], 0.0))
        sigma[projected.valid] = np.where(measured.valid, worst, np.nan)
    return PlaneSigma(x, y, projected.points, sigma)


def plane_figures(ctx: Context) -> list[Figure]:
    """One figure per plane of the report (none without planes)."""
    return [
        _plane_figure(ctx, name, plane, number) for number, (name, plane) in enumerate(ctx.planes)
    ]


def tilt_deg(plane: Plane) -> float:
    """The angle between the plane's normal and the optical axis (degrees; 0 facing the camera)."""
    return math.degrees(math.acos(min(1.0, abs(float(plane.normal[2])))))


def _plane_figure(ctx: Context, name: str, plane: Plane, number: int) -> Figure:
    profile = ctx.profile
    sigma = plane_sigma(profile, plane) if profile.covariance is not None else None
    x0, y0, x1, y1 = plane.extent
    fig, (top, image) = new_figure(4.2, ncols=2, width_ratios=(1.0, 1.0))
    if sigma is not None:
        im = top.imshow(
            np.ma.masked_invalid(sigma.sigma),
            extent=(x0, x1, y1, y0),
            cmap="magma_r",
            interpolation="bilinear",
            vmin=0.0,
            vmax=float(np.nanmax(sigma.sigma)) if sigma.valid.any() else 1.0,
        )
        colour_bar(fig, top, im, sigma.sigma, "1σ of a measured point, worst direction (mm)")
    else:
        top.text(0.5, 0.5, NO_COVARIANCE, transform=top.transAxes, ha="center", fontsize=9)
    box = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])
    top.plot(box[:, 0], box[:, 1], color="black", lw=1.0, ls="--", label="target's extent")
    top.scatter(
        plane.object_points[:, 0], plane.object_points[:, 1], s=4, color="#0072B2", label="points"
    )
    top.set_xlim(x0 - 0.05 * (x1 - x0), x1 + 0.05 * (x1 - x0))
    top.set_ylim(y1 + 0.05 * (y1 - y0), y0 - 0.05 * (y1 - y0))
    top.set_aspect("equal")
    top.set_xlabel("X on the plane (mm)", fontsize=8)
    top.set_ylabel("Y on the plane (mm)", fontsize=8)
    top.set_title(f"top view of plane {name!r}, {x1 - x0:.4g} × {y1 - y0:.4g} mm", fontsize=9)
    top.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncols=2)
    top.tick_params(labelsize=7)
    _image_panel(image, profile, plane, box)
    scale = mm_per_pixel(profile, plane)
    caption = (
        f"Plane {name!r}: the extent its target covered, X {x0:.4g} to {x1:.4g} mm, "
        f"Y {y0:.4g} to {y1:.4g} mm ({x1 - x0:.4g} × {y1 - y0:.4g} mm, {plane.n_points} "
        f"points), in the plane's frame (the target's own axes, {plane.thickness:g} mm under "
        f"its face); right, where it lies in the image. Pose: {plane.distance_mm:.4g} mm from "
        f"the camera, tilted {tilt_deg(plane):.3g}° from facing it; the view's RMS "
        f"{plane.rms_px:.3g} px; "
        + (
            f"{scale:.4g} mm per pixel at the image centre."
            if scale is not None
            else "the image centre's ray misses the plane (no mm per pixel there)."
        )
        + " "
        + _sigma_text(sigma)
        + (f" {plane.ambiguity}" if plane.ambiguity else "")
        + (f" {ctx.planes_note}" if ctx.planes_note else "")
    )
    return Figure(
        f"{PLANE_KEY}{name}", f"{9 + number}. Measuring plane {name!r}", caption, png_bytes(fig)
    )


def _sigma_text(sigma: PlaneSigma | None) -> str:
    if sigma is None:
        return f"1σ in mm: {NO_COVARIANCE} (the profile carries no parameter covariance)."
    if not sigma.valid.any():
        return "1σ in mm: no point of the extent projects into the image."
    s = sigma.sigma[sigma.valid]
    return (
        f"1σ of a measured point over the extent (worst direction): median "
        f"{float(np.median(s)):.3g} mm, max {float(np.max(s)):.3g} mm, min "
        f"{float(np.min(s)):.3g} mm. It covers {COVERS}"
    )


def _image_panel(ax: Any, profile: Profile, plane: Plane, box: FloatArray) -> None:
    edge = np.concatenate(
        [np.linspace(a, b, 50, endpoint=False) for a, b in itertools.pairwise(box)]
    )
    outline = plane_to_pixels(profile, plane, edge, sources=()).points
    ax.plot(outline[:, 0], outline[:, 1], color="black", lw=1.0, ls="--", label="extent")
    ax.scatter(plane.pixels[:, 0], plane.pixels[:, 1], s=4, color="#0072B2", label="pixels")
    image_axes(ax, profile.image_size)
    ax.set_title("in the raw image (px)", fontsize=9)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncols=2)
