"""The report's figures of the trust checks: projection uncertainty and the diff between versions.

:func:`diff_png` draws a :class:`calib.checks.diff.ProjectionDiff` alone (the service's
``/diff`` PNG); the report draws both from its context.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from calib.checks.diff import ProjectionDiff, projection_diff
from calib.checks.uncertainty import COVERS, candidate_profiles, model_error, uncertainty_grid
from calib.report.axes import (
    DRAWING,
    colour_bar,
    heatmap,
    heatmap_grid,
    new_figure,
    outline,
    png_bytes,
    px_label,
)
from calib.report.context import Context
from calib.report.document import Figure

if TYPE_CHECKING:
    pass


def model_disagreement(ctx: Context) -> tuple[str, float] | None:
    """The candidate that disagrees most with the chosen fit over the data region, and by how much.

    The max of :func:`calib.checks.uncertainty.model_error` over the candidates of
    the report's comparison (:func:`calib.checks.uncertainty.candidate_profiles`);
    None without one.
    """
    error = model_error(ctx.profile, candidate_profiles(ctx.profile, ctx.comparison))
    return None if error.max is None else (error.worst, error.max)


def uncertainty_figure(ctx: Context) -> Figure | None:
    """The projection uncertainty heatmap, or None (and why, in ``ctx.missing``).

    It needs a profile with the parameter covariance.
    """
    cov = ctx.profile.covariance
    if cov is None:
        ctx.missing.append(
            (
                "Projection uncertainty",
                "needs a profile with the parameter covariance (calibrated by this version "
                "of undistort, not imported)",
            )
        )
        return None
    grid = uncertainty_grid(ctx.profile, heatmap_grid(ctx.size))
    s = grid.summary()
    w, h = ctx.size
    fig, (ax,) = new_figure(7.5 * h / w + 0.6, ncols=1, width=8.5)
    # outside the data region the value is extrapolated: not drawn (blank), only its max named
    inside = np.where(grid.covered, grid.sigma, np.nan)
    im = heatmap(ax, inside, ctx.size, "magma_r", grid.covered)
    colour_bar(fig, ax, im, inside, "1σ uncertainty, worst direction (px)")
    if ctx.views is not None:
        uv = np.concatenate([v.image_points for v in ctx.views])
        ax.scatter(uv[:, 0], uv[:, 1], s=2, color="#1f77b4", label="corners")
    outline(ax, cov.coverage, "data region (corners' hull)")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(
        f"noise only: median {px_label(s['median_covered'] or math.nan)}, max "
        f"{px_label(s['max_covered'] or math.nan)} in the data region (blank outside: "
        f"extrapolated, up to {px_label(s['max'] or math.nan)})"
    )
    disagreement = model_disagreement(ctx)
    model_error = (
        ""
        if disagreement is None
        else f" The model's own error, which it does not include: the candidate models that "
        f"fit these data disagree by up to {px_label(disagreement[1])} in the data region "
        f"({disagreement[0]} against the chosen fit, after the best-fitting rotation)."
    )
    caption = (
        "Projection uncertainty at infinity: the 1σ spread of each raw pixel's ray, after the "
        "best-fitting rotation, in its worst direction (from the refinement's covariance, "
        f"σ = {cov.sigma_px:.3g} px from the residuals; docs/conventions.md). It covers "
        f"{COVERS}{model_error}"
    )
    return Figure("uncertainty", "7. Projection uncertainty", caption, png_bytes(fig))


def diff_figure(ctx: Context) -> Figure | None:
    """The difference heatmap from the previous calibration, or None without one."""
    if ctx.previous is None:  # a first calibration: nothing to compare with, nothing missing
        return None
    diff = projection_diff(ctx.previous, ctx.profile, ctx.size, heatmap_grid(ctx.size))
    png = _diff_png(diff)
    s, c = diff.stats(), diff.stats(diff.covered) if diff.covered.any() else None
    caption = (
        "The pixel difference between the previous calibration and this one over the image, "
        f"after the best-fitting rotation (fitted over the {diff.fit_region}), as "
        f"mrcal-show-projection-diff: median {px_label(s['median'] or math.nan)}, p95 "
        f"{px_label(s['p95'] or math.nan)}, max {px_label(s['max'] or math.nan)}"
        + (
            f"; where both data are: median {px_label(c['median'] or math.nan)}, max "
            f"{px_label(c['max'] or math.nan)}."
            if c
            else "."
        )
    )
    return Figure("diff", "8. Difference to the previous calibration", caption, png)


def diff_png(diff: ProjectionDiff) -> bytes:
    """The heatmap of a :class:`calib.checks.diff.ProjectionDiff` as PNG (the report's figure 8)."""
    with DRAWING:
        return _diff_png(diff)


def _diff_png(diff: ProjectionDiff) -> bytes:
    w, h = diff.size
    fig, (ax,) = new_figure(7.5 * h / w + 0.6, ncols=1, width=8.5)
    im = heatmap(ax, diff.difference, diff.size, "viridis", diff.covered)
    colour_bar(fig, ax, im, diff.difference, "projection difference (px)")
    if diff.covered.any():
        ax.contour(
            diff.pixels[..., 0],
            diff.pixels[..., 1],
            diff.covered.astype(float),
            levels=[0.5],
            colors="white",
            linewidths=1.2,
            linestyles="--",
        )
    s = diff.stats()
    ax.set_title(
        f"median {px_label(s['median'] or math.nan)}, max {px_label(s['max'] or math.nan)}"
        + (" (dashed: where both data are)" if diff.covered.any() else "")
    )
    return png_bytes(fig)
