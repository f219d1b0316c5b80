"""The report's pictures, drawn with matplotlib (Agg, object-oriented API, no pyplot state).

:func:`draw_figures` draws, from a :class:`calib.report.context.Context`: the lens
(f(r), ``radial``, or h(theta) of a wide-angle profile, ``angular``:
:mod:`calib.report.lens_figure`), straight lines (``lines``), residual vectors
and per-view statistics (``residual_vectors``, ``residual_stats``), their structure
(``residual_structure``, :mod:`calib.report.structure_figure`), corner
coverage (``coverage``), one image before and after (``image``) and the
measuring planes' metric views (``plane-NAME``, :mod:`calib.report.plane_figure`). A figure
that needs data the context lacks is left out and noted in ``ctx.missing``.
Matplotlib is imported only here, when a report is drawn; reports drawn in
several threads are drawn one at a time.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray, Intrinsics
from calib.jsonsafe import finite_or_none
from calib.maps.remap import undistort_image
from calib.models import LensModel
from calib.points import undistort_points
from calib.report.axes import (
    DRAWING,
    FIG_WIDTH,
    image_axes,
    magnification,
    new_figure,
    png_bytes,
    px_label,
    round_125,
    short_name,
    times_label,
)
from calib.report.context import PALETTE, Context, Fit, camera_of, number_dict, ray_angles
from calib.report.document import Figure
from calib.report.lens_figure import lens_figure
from calib.report.plane_figure import plane_figures
from calib.report.structure_figure import structure_figure
from calib.report.trust_figures import diff_figure, uncertainty_figure
from calib.simulate import straight_lines
from calib.targets.views import View

if TYPE_CHECKING:
    pass


#: The straight-lines grid: lines per direction and samples per line.
GRID_LINES = 11


GRID_SAMPLES = 101


#: Cells of the coverage grid along the image width.
COVERAGE_CELLS = 12


#: Views shown as residual-vector panels (the worst ones when there are more).
MAX_VIEW_PANELS = 16


def draw_figures(ctx: Context) -> list[Figure]:
    """Every figure the context has the data for, in report order."""
    with DRAWING:
        figures: list[Figure] = [lens_figure(ctx), _lines_figure(ctx)]
        for draw in (
            _residual_vectors_figure,
            _residual_stats_figure,
            structure_figure,
            _coverage_figure,
            _image_figure,
            uncertainty_figure,
            diff_figure,
        ):
            fig = draw(ctx)
            if fig is not None:
                figures.append(fig)
        figures.extend(plane_figures(ctx))
    return figures


def _grid_lines(size: tuple[int, int]) -> FloatArray:
    """``(2 GRID_LINES, GRID_SAMPLES, 2)`` horizontal and vertical lines spanning the image.

    The grid of :func:`calib.simulate.straight_lines`.
    """
    w, h = size
    t = np.linspace(0.0, 1.0, GRID_SAMPLES)
    lines = []
    for s in np.linspace(0.05, 0.95, GRID_LINES):
        lines.append(np.stack([t * (w - 1), np.full_like(t, s * (h - 1))], axis=1))
        lines.append(np.stack([np.full_like(t, s * (w - 1)), t * (h - 1)], axis=1))
    return np.stack(lines)


def _lines_figure(ctx: Context) -> Figure:
    ref_name, ref_K, ref_model = ctx.reference
    camera = ctx.truth or camera_of(ref_K, ref_model, ctx.size)
    ideal = _grid_lines(ctx.size)
    raw = ref_K.pixels_from_normalized(ref_model.distort(ref_K.normalized_from_pixels(ideal)))
    compared = [f for f in ctx.fits if ctx.truth is not None or f is not ctx.primary]
    backs: list[tuple[Fit, FloatArray, dict[str, float]]] = []
    for fit in compared:
        xy, _ = fit.model.undistort(fit.intrinsics.normalized_from_pixels(raw))
        back = fit.intrinsics.pixels_from_normalized(xy)
        backs.append((fit, back, straight_lines(camera, fit.intrinsics, fit.model)))
    errors = [float(np.nanmax(np.linalg.norm(b - ideal, axis=-1))) for _, b, _ in backs]
    largest = max([e for e in errors if math.isfinite(e)], default=0.0)
    mag = magnification(largest, ctx.size)
    ncols = max(2, min(4, 1 + len(backs)))
    nrows = math.ceil((1 + len(backs)) / ncols)
    w, h = ctx.size
    fig, axes = new_figure(FIG_WIDTH / ncols * h / w * nrows + 0.5, ncols, nrows)
    axes_list = list(np.ravel(axes))
    first = axes_list[0]
    for line in ideal:
        first.plot(line[:, 0], line[:, 1], color="#BBBBBB", lw=0.8)
    for line in raw:
        first.plot(line[:, 0], line[:, 1], color="black", lw=1.0)
    first.set_title(f"as imaged through {ref_name}", fontsize=9)
    for ax, (fit, back, numbers) in zip(axes_list[1:], backs, strict=False):
        shown = ideal + mag * (back - ideal)
        for line in ideal:
            ax.plot(line[:, 0], line[:, 1], color="#BBBBBB", lw=0.8)
        for line in shown:
            ax.plot(line[:, 0], line[:, 1], color=fit.colour, lw=1.0)
        against = "deviation" if ctx.truth is not None else f"vs {ref_name}"
        ax.set_title(
            f"{fit.name}\n{against} {px_label(numbers['max_deviation_px'])}, "
            f"bow {px_label(numbers['max_bow_px'])}",
            fontsize=9,
        )
    for ax in axes_list:
        image_axes(ax, ctx.size)
    for ax in axes_list[1 + len(backs) :]:
        ax.set_visible(False)
    if backs and ctx.truth is not None:
        caption = (
            f"A grid of straight lines is distorted by {ref_name} and undistorted by each fit "
            f"(its own intrinsics and lens); the error is drawn magnified {times_label(mag)}. "
            "Deviation: largest distance from the true line; bow: from the best straight "
            "line through the result (px)."
        )
    elif backs:
        caption = (
            "No true lens is known here: a grid of straight lines is imaged through the "
            f"chosen fit, {ref_name}, and undistorted by each other fit (its own intrinsics "
            f"and lens), drawn magnified {times_label(mag)}. The figures are how far each "
            f"model disagrees with {ref_name} (largest distance, and bow from the best straight "
            "line, px), not errors: which one is right is not shown here. Near the corners, "
            "beyond the data, the models extrapolate and disagree most."
        )
    else:
        caption = (
            f"The grid of straight lines as the lens ({ref_name}) images it. With the "
            "full result (every fitted model) or the truth, each model's undistortion of it is "
            "drawn too."
        )
    return Figure("lines", "2. Straight lines", caption, png_bytes(fig))


def _per_view(ctx: Context) -> list[tuple[str, FloatArray, FloatArray, NDArray[np.bool_]]] | None:
    """``(name, observed (n, 2), residuals (n, 2), outlier (n,))`` per view of the profile's fit."""
    res = ctx.primary.result
    if res is None or ctx.views is None:
        return None
    out = []
    start = 0
    flags = res.outlier_mask
    for view in ctx.views:
        n = len(view.image_points)
        sl = slice(start, start + n)
        out.append((view.name, view.image_points, res.residuals[sl], flags[sl]))
        start += n
    return out


def _residual_vectors_figure(ctx: Context) -> Figure | None:
    per_view = _per_view(ctx)
    if per_view is None:
        ctx.missing.append(
            (
                "Residual vectors over the image",
                "needs the full result and its correspondences (the calibration images or "
                "points file)",
            )
        )
        return None
    res = ctx.primary.result
    assert res is not None
    shown = per_view
    if len(per_view) > MAX_VIEW_PANELS:
        worst = sorted(per_view, key=lambda v: -float(np.mean(np.sum(v[2] ** 2, axis=1))))
        keep = {v[0] for v in worst[:MAX_VIEW_PANELS]}
        shown = [v for v in per_view if v[0] in keep]
    w, h = ctx.size
    lengths = np.concatenate([np.linalg.norm(r[~o], axis=1) for _, _, r, o in per_view])
    largest = float(np.max(lengths))
    mag = magnification(float(np.percentile(lengths, 90)), ctx.size, share=0.08)
    ncols = min(4, len(shown))
    nrows = math.ceil(len(shown) / ncols)
    fig, axes = new_figure((FIG_WIDTH / ncols) * (h / w) * nrows + 0.4 * nrows, ncols, nrows)
    axes_list = list(np.ravel(axes))
    key_px = round_125(float(np.percentile(lengths, 90)))
    for ax, (name, uv_all, r_all, out) in zip(axes_list, shown, strict=False):
        uv, r = uv_all[~out], r_all[~out]
        rms = math.sqrt(float(np.mean(np.sum(r**2, axis=1)))) if len(r) else math.nan
        ax.scatter(uv[:, 0], uv[:, 1], s=2, color="#888888")
        if out.any():  # rejected corners: a red cross, not an arrow (they did not count)
            ax.scatter(
                uv_all[out, 0], uv_all[out, 1], s=28, marker="x", color="#C00000", linewidths=1.2
            )
        arrows = ax.quiver(
            uv[:, 0],
            uv[:, 1],
            r[:, 0] * mag,
            r[:, 1] * mag,
            angles="xy",
            scale_units="xy",
            scale=1.0,
            color=ctx.primary.colour if ctx.primary.colour != "#000000" else PALETTE[0],
            width=0.005,
        )
        ax.quiverkey(
            arrows,
            0.80,
            0.06,
            key_px * mag,
            f"{key_px:g} px",
            labelpos="W",
            fontproperties={"size": 7},
        )
        rejected = f", {int(out.sum())} rejected" if out.any() else ""
        ax.set_title(f"{short_name(name)}: RMS {rms:.3g} px{rejected}", fontsize=9)
        image_axes(ax, ctx.size)
    for ax in axes_list[len(shown) :]:
        ax.set_visible(False)
    note = (
        f" The {MAX_VIEW_PANELS} views with the largest RMS of {len(per_view)} are shown."
        if len(shown) < len(per_view)
        else ""
    )
    caption = (
        f"Residuals (observed minus predicted) of {ctx.primary.name} at every corner, "
        f"magnified {times_label(mag)}; the largest is {largest:.3g} px. Systematic patterns (all "
        "vectors pointing outwards near the edge, swirls) mean the model or the detection is "
        f"wrong; a random cloud is noise. Red crosses: the {res.n_outliers} corners the robust "
        "refinement rejected as outliers (the RMS is over the others)." + note
    )
    return Figure("residual_vectors", "3a. Residual vectors per view", caption, png_bytes(fig))


def _residual_stats_figure(ctx: Context) -> Figure | None:
    res = ctx.primary.result
    per_view_rms: dict[str, float] = (
        res.per_view_rms
        if res is not None
        else number_dict(ctx.profile.quality.get("per_view_rms"))
    )
    if not per_view_rms:
        ctx.missing.append(("Per-view RMS", "the profile records no per-view RMS"))
        return None
    per_view = _per_view(ctx)
    panels = 1 + (res is not None) + (per_view is not None)
    fig, axes = new_figure(3.6, ncols=panels)
    axes_list = list(np.ravel(axes))
    bars = axes_list[0]
    names = list(per_view_rms)
    values = np.array([per_view_rms[n] for n in names])
    total = res.rms if res is not None else finite_or_none(ctx.profile.quality.get("rms"))
    colour = ctx.primary.colour if ctx.primary.colour != "#000000" else PALETTE[0]
    bars.bar(range(len(names)), values, color=colour)
    if total is not None:
        bars.axhline(total, color="black", lw=1.0, ls="--", label=f"overall {total:.3g} px")
        bars.legend(fontsize=8)
    bars.set_xticks(range(len(names)))
    bars.set_xticklabels(
        [short_name(n) for n in names], rotation=60 if len(names) > 6 else 0, ha="right", fontsize=7
    )
    bars.set_ylabel("RMS (px)")
    bars.set_title("RMS per view")
    bars.grid(axis="y", alpha=0.3)
    caption = "Left: RMS reprojection error of each view and overall."
    if res is not None:
        cloud = axes_list[1]
        cloud.scatter(res.residuals[:, 0], res.residuals[:, 1], s=3, alpha=0.5, color=colour)
        lim = 1.1 * float(np.max(np.abs(res.residuals))) or 1.0
        cloud.set_xlim(-lim, lim)
        cloud.set_ylim(lim, -lim)
        cloud.set_aspect("equal")
        cloud.axhline(0, color="#999999", lw=0.6)
        cloud.axvline(0, color="#999999", lw=0.6)
        mean = res.residuals.mean(axis=0)
        cloud.set_title(f"residuals (mean {mean[0]:+.3f}, {mean[1]:+.3f} px)")
        cloud.set_xlabel("du (px)")
        cloud.set_ylabel("dv (px)")
        caption += " Middle: every residual (du, dv); an off-centre or elongated cloud is a bias."
    if per_view is not None:
        radial = axes_list[-1]
        K = ctx.primary.intrinsics
        uv = np.concatenate([p for _, p, _, _ in per_view])
        r = np.concatenate([q for _, _, q, _ in per_view])
        rejected = np.concatenate([o for _, _, _, o in per_view])
        if ctx.angular:  # a wide-angle lens: against the ray's angle from the axis
            dist_all = np.degrees(ray_angles(K, ctx.primary.model, uv))
        else:
            dist_all = np.hypot(uv[:, 0] - K.u0, uv[:, 1] - K.v0)
        mag_all = np.linalg.norm(r, axis=1)
        if rejected.any():
            radial.scatter(
                dist_all[rejected],
                mag_all[rejected],
                s=16,
                marker="x",
                color="#C00000",
                label="rejected",
            )
        keep = ~rejected & np.isfinite(dist_all)
        dist, mag = dist_all[keep], mag_all[keep]
        radial.scatter(dist, mag, s=3, alpha=0.5, color=colour)
        edges = np.linspace(0.0, float(dist.max()) * 1.0001, 11)
        idx = np.digitize(dist, edges) - 1
        centres, rms_bins = [], []
        for b in range(len(edges) - 1):
            sel = idx == b
            if np.count_nonzero(sel) >= 3:
                centres.append(0.5 * (edges[b] + edges[b + 1]))
                rms_bins.append(math.sqrt(float(np.mean(mag[sel] ** 2))))
        radial.plot(centres, rms_bins, color="black", lw=1.5, marker="o", ms=3, label="RMS per bin")
        radial.legend(fontsize=8)
        radial.set_ylabel("|residual| (px)")
        radial.grid(alpha=0.3)
        if ctx.angular:
            radial.set_xlabel("angle from the optical axis θ (degrees)")
            radial.set_title("residuals against θ")
            where = "the angle of the corner's ray from the optical axis"
        else:
            radial.set_xlabel("distance from the principal point (px)")
            radial.set_title("residuals against radius")
            where = "the distance from the principal point"
        caption += (
            f" Right: residual length against {where}; a rising "
            "RMS curve means the model bends away from the lens towards the edge."
        )
    return Figure("residual_stats", "3b. Residual statistics", caption, png_bytes(fig))


def _coverage_figure(ctx: Context) -> Figure | None:
    if ctx.views is None:
        ctx.missing.append(
            ("Corner coverage", "needs the correspondences (the calibration images or points file)")
        )
        return None
    w, h = ctx.size
    uv = np.concatenate([v.image_points for v in ctx.views])
    nx = COVERAGE_CELLS
    ny = max(1, round(nx * h / w))
    counts, _, _ = np.histogram2d(uv[:, 1], uv[:, 0], bins=(ny, nx), range=((0, h), (0, w)))
    covered = float(np.count_nonzero(counts)) / counts.size
    fig, (ax,) = new_figure(7.5 * h / w + 0.6, ncols=1, width=8.5)
    shown = np.ma.masked_equal(counts, 0)
    im = ax.imshow(
        shown,
        extent=(-0.5, w - 0.5, h - 0.5, -0.5),
        cmap="Greens",
        alpha=0.55,
        interpolation="nearest",
        vmin=0,
    )
    fig.colorbar(im, ax=ax, fraction=0.035, pad=0.02, label="corners per cell")
    for i, view in enumerate(ctx.views):
        p = view.image_points
        ax.scatter(p[:, 0], p[:, 1], s=3, color=PALETTE[i % len(PALETTE)])
    hull = cv2.convexHull(uv.astype(np.float32)).reshape(-1, 2)
    ax.fill(hull[:, 0], hull[:, 1], fill=False, ec="black", lw=1.0, ls="--")
    K, model = ctx.primary.intrinsics, ctx.primary.model
    reach = ""
    if ctx.angular:
        reach = _angular_coverage(ax, ctx)
    elif ctx.r_points is not None:
        curve = _radius_curve(K, model, ctx.r_points)
        ax.plot(curve[:, 0], curve[:, 1], color="#555555", lw=1.4, label="farthest point's radius")
        reach = (
            f" Outside the solid grey curve (the radius of the farthest calibration point, "
            f"{100 * ctx.r_points / ctx.r_corner:.0f}% of the corner radius) the model "
            "extrapolates."
        )
    valid = float(model.valid_radius(ctx.r_corner))
    if not ctx.angular and valid < ctx.r_corner:
        curve = _radius_curve(K, model, valid)
        ax.plot(curve[:, 0], curve[:, 1], color="#B00020", lw=1.4, label="valid radius")
        reach += " Red: the valid radius; beyond it the model is not usable."
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="lower right")
    image_axes(ax, ctx.size)
    ax.set_title(
        f"{len(uv)} corners in {len(ctx.views)} views; {100 * covered:.0f}% of the "
        f"{nx}x{ny} cells have data"
    )
    caption = (
        "Where the calibration has data: every corner (one colour per view), corners per cell, "
        "and their convex hull (dashed)." + reach
    )
    return Figure("coverage", "4. Corner coverage", caption, png_bytes(fig))


def _angular_coverage(ax: Any, ctx: Context) -> str:
    """The data's largest angle and the valid angle drawn on the coverage axes; their caption."""
    K, model = ctx.primary.intrinsics, ctx.primary.model
    reach = ""
    if ctx.theta_points is not None and ctx.theta_corner:
        curve = _angle_curve(K, model, ctx.theta_points)
        ax.plot(curve[:, 0], curve[:, 1], color="#555555", lw=1.4, label="largest data angle")
        reach = (
            " Outside the solid grey curve (the rays of the calibration's largest angle from "
            f"the axis, {math.degrees(ctx.theta_points):.1f}°, the corners being at "
            f"{math.degrees(ctx.theta_corner):.1f}°) the model extrapolates."
        )
    valid = float(model.valid_angle())
    if ctx.theta_corner is not None and (valid < ctx.theta_corner or not ctx.corners_in_field):
        curve = _angle_curve(K, model, valid)
        ax.plot(curve[:, 0], curve[:, 1], color="#B00020", lw=1.4, label="valid angle")
        reach += (
            f" Red: the valid angle, {math.degrees(valid):.1f}°; beyond it the model is not usable."
        )
    return reach


def _angle_curve(K: Intrinsics, model: LensModel, theta: float, samples: int = 361) -> FloatArray:
    """The pixels ``(samples, 2)`` of the rays at angle ``theta`` from the axis (a cone)."""
    t = np.linspace(0.0, 2.0 * math.pi, samples)
    inside = theta * (1.0 - 1e-12)  # a hair inside, so the valid angle itself is drawn
    s = math.sin(inside)
    rays = np.stack([s * np.cos(t), s * np.sin(t), np.full_like(t, math.cos(inside))], axis=1)
    xy_d, _ = model.distort_rays(rays)
    return K.pixels_from_normalized(xy_d)


def _radius_curve(K: Intrinsics, model: LensModel, r: float, samples: int = 361) -> FloatArray:
    """The pixels ``(samples, 2)`` of the undistorted circle of radius ``r``."""
    t = np.linspace(0.0, 2.0 * math.pi, samples)
    xy = r * np.stack([np.cos(t), np.sin(t)], axis=1)
    return K.pixels_from_normalized(model.distort(xy))


def _image_figure(ctx: Context) -> Figure | None:
    if ctx.image is None:
        ctx.missing.append(("Before/after image", "needs one calibration image"))
        return None
    K, model = ctx.primary.intrinsics, ctx.primary.model
    image = ctx.image
    if image.dtype != np.uint8:
        image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    after = undistort_image(image, K, model)
    fig, (before_ax, after_ax) = new_figure(FIG_WIDTH / 2 * image.shape[0] / image.shape[1] + 0.6)
    cmap = "gray" if image.ndim == 2 else None
    shown = image if image.ndim == 2 else image[..., ::-1]
    before_ax.imshow(shown, cmap=cmap, vmin=0, vmax=255)
    after_ax.imshow(after if after.ndim == 2 else after[..., ::-1], cmap=cmap, vmin=0, vmax=255)
    view = next((v for v in ctx.views or [] if v.name == ctx.image_name), None)
    caption = (
        f"{short_name(ctx.image_name) or 'A calibration image'} as taken (left) and undistorted by "
        f"{ctx.primary.name} with the same camera matrix (right)."
    )
    if view is not None:
        rows = _board_rows(view)
        fixed = undistort_points(view.image_points, K, model, P=K.K)
        bows, bows_before = [], []
        for row in rows:
            before_ax.plot(
                view.image_points[row, 0], view.image_points[row, 1], color="#D55E00", lw=1
            )
            after_ax.plot(fixed[row, 0], fixed[row, 1], color="#009E73", lw=1)
            bows.append(_bow(fixed[row]))
            bows_before.append(_bow(view.image_points[row]))
        if bows:
            caption += (
                " The board's rows and columns are drawn through the detected corners; after "
                f"undistortion they are straight to {max(bows):.3g} px, before "
                f"{max(bows_before):.3g} px (largest distance of a corner from its line's best "
                "straight line)."
            )
    before_ax.set_title("before")
    after_ax.set_title("after")
    for ax in (before_ax, after_ax):
        ax.set_xticks([])
        ax.set_yticks([])
    return Figure("image", "6. Before and after undistortion", caption, png_bytes(fig))


def _board_rows(view: View) -> list[NDArray[np.int64]]:
    """Indices of the points of each target row and column, ordered along it.

    A row or column is points of equal Y or X, at least 3 of them.
    """
    obj = view.object_points
    rows = []
    for axis in (1, 0):
        for value in np.unique(np.round(obj[:, axis], 9)):
            idx = np.flatnonzero(np.isclose(obj[:, axis], value, atol=1e-9))
            if len(idx) >= 3:
                rows.append(idx[np.argsort(obj[idx, 1 - axis])])
    return rows


def _bow(points: FloatArray) -> float:
    """Largest distance of ``points`` (n, 2) from their best straight line."""
    finite = points[np.isfinite(points).all(axis=1)]
    if len(finite) < 3:
        return math.nan
    centred = finite - finite.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return float(np.max(np.abs(centred @ vt[1])))
