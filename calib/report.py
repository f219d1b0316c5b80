"""The calibration report: the pictures an engineer looks at before trusting a calibration.

:func:`make_report` draws, for a calibration profile and whatever else is at
hand (the full result with every fitted model, the correspondences, one
calibration image, the true camera of a simulation):

1. ``radial``: f(r) of every fitted model over [0, the image corner's
   radius], the knots r1.. and r2, the data reach and the valid radius marked
   (the seed's Fig. 2), and how far each model's radial displacement is from
   the reference (the truth, or the profile's model), in pixels;
2. ``lines``: a grid of straight lines distorted by the reference lens and
   undistorted by each fit, the error magnified (the seed's Fig. 3);
3. ``residual_vectors``: the residual vectors of every view over the image,
   magnified; ``residual_stats``: per-view RMS, the residual cloud and the
   residuals against the radius;
4. ``coverage``: where in the image the calibration has corners and where the
   model extrapolates;
5. the model-selection table and the parameter standard deviations (HTML
   tables, not pictures);
6. ``image``: one calibration image before and after undistortion, the board
   rows drawn through the corners.

A figure that needs data the caller did not give is left out, and the report
says what it would need. :meth:`Report.html` is one self-contained HTML page
(PNG images inline as ``data:`` URIs). Matplotlib (Agg, object-oriented API,
no pyplot state) is imported only when a report is made; reports made in
several threads are drawn one at a time.
"""

from __future__ import annotations

import base64
import html
import io
import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.calibrate import CalibrationResult, ModelComparison, View
from calib.camera import FloatArray, Intrinsics
from calib.errors import InvalidInputError
from calib.maps import undistort_image
from calib.models import LensModel, RadialModel
from calib.profile import Profile
from calib.projection import undistort_points
from calib.simulate import VirtualCamera, straight_lines

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure as MplFigure

#: Resolution of the PNG figures (dots per inch of matplotlib's inches).
DPI = 110
#: Width of every figure in inches (the page shows it at most 1100 px wide).
FIG_WIDTH = 11.0
#: Samples of f(r) between 0 and the corner radius.
RADIAL_SAMPLES = 600
#: The straight-lines grid: lines per direction and samples per line.
GRID_LINES = 11
GRID_SAMPLES = 101
#: The magnified error of a picture spans about this share of the image diagonal.
MAGNIFIED_SHARE = 0.04
#: Cells of the coverage grid along the image width.
COVERAGE_CELLS = 12
#: Views shown as residual-vector panels (the worst ones when there are more).
MAX_VIEW_PANELS = 16
#: Colours of the fits, in fit order (colour-blind-safe, Okabe-Ito).
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442")
#: Matplotlib is not thread-safe (its font cache and text layout are shared), so
#: reports made in several threads (the service's thread pool) draw one at a time.
_DRAWING = threading.Lock()


@dataclass(frozen=True)
class Figure:
    """One picture of the report: a key, a title, a caption and the PNG bytes."""

    key: str
    title: str
    caption: str
    png: bytes


@dataclass(frozen=True)
class Report:
    """A calibration report: its figures, its tables and what could not be drawn.

    Attributes:
        title: the page title.
        summary: ``(label, value)`` rows of the headline figures.
        figures: the pictures, in report order.
        tables: ``(title, HTML table)`` pairs (model selection, standard deviations).
        warnings: what an engineer must look at before trusting the profile.
        missing: ``(what, why)`` for every figure that was left out.
    """

    title: str
    summary: tuple[tuple[str, str], ...]
    figures: tuple[Figure, ...]
    tables: tuple[tuple[str, str], ...]
    warnings: tuple[str, ...] = ()
    missing: tuple[tuple[str, str], ...] = ()

    def figure(self, key: str) -> Figure:
        """The figure called ``key``.

        Raises:
            KeyError: no such figure in this report.
        """
        for fig in self.figures:
            if fig.key == key:
                return fig
        raise KeyError(key)

    def html(self) -> str:
        """The report as one self-contained HTML page (no external assets)."""
        return _render_html(self)


@dataclass(frozen=True)
class _Fit:
    """A fitted model as the figures see it (a result, or a bare profile)."""

    name: str
    intrinsics: Intrinsics
    model: LensModel
    result: CalibrationResult | None
    colour: str


@dataclass
class _Context:
    profile: Profile
    fits: list[_Fit]
    primary: _Fit
    comparison: ModelComparison | None
    views: list[View] | None
    image: NDArray[Any] | None
    image_name: str
    truth: VirtualCamera | None
    r_corner: float
    r_points: float | None
    missing: list[tuple[str, str]] = field(default_factory=list)

    @property
    def size(self) -> tuple[int, int]:
        return self.profile.image_size

    @property
    def reference(self) -> tuple[str, Intrinsics, LensModel]:
        """The lens the others are compared with: the truth if known, else the profile's."""
        if self.truth is not None:
            return "truth", self.truth.intrinsics, self.truth.model
        return self.primary.name, self.primary.intrinsics, self.primary.model


# -- entry point -------------------------------------------------------------------


def make_report(
    profile: Profile,
    *,
    result: CalibrationResult | ModelComparison | None = None,
    views: Sequence[View] | None = None,
    image: NDArray[Any] | None = None,
    image_name: str = "",
    truth: VirtualCamera | Profile | None = None,
    title: str = "Calibration report",
) -> Report:
    """Draw the report of a calibration.

    Args:
        profile: the calibration the report is about (e.g. a camera's active
            version). Alone it gives f(r), the straight-lines picture and the
            per-view RMS it records.
        result: the full result it came from (``undistort calibrate --json``;
            a :class:`ModelComparison` adds every fitted model and the
            selection table); its fit named in ``profile.quality["fit"]`` is the
            profile's, the others are drawn beside it.
        views: the correspondences the result was fitted on, in its order:
            they place the residuals in the image and give the coverage.
        image: one calibration image ``(H, W)`` or ``(H, W, 3)`` of the
            profile's size, for the before/after picture.
        image_name: its name; when it is a view's name, that view's corners are drawn.
        truth: the true camera of simulated data (a virtual camera, or a
            profile of it); f(r) and the straight lines are then compared with it.
        title: the page title.

    Returns:
        The :class:`Report`; ``report.html()`` is the page.

    Raises:
        InvalidInputError: an image of another size than the profile's, or views
            that do not belong to the result (other point counts or names).

    Example:
        >>> from calib.models import make_model
        >>> lens = make_model("r2r4", {"k1": -0.2, "k2": 0.05})
        >>> report = make_report(Profile(Intrinsics(500, 0, 500, 319.5, 239.5), lens, (640, 480)))
        >>> [f.key for f in report.figures]
        ['radial', 'lines']
    """
    ctx = _context(profile, result, views, image, image_name, truth)
    with _DRAWING:
        figures: list[Figure] = [_radial_figure(ctx), _lines_figure(ctx)]
        for draw in (
            _residual_vectors_figure,
            _residual_stats_figure,
            _coverage_figure,
            _image_figure,
        ):
            fig = draw(ctx)
            if fig is not None:
                figures.append(fig)
    return Report(
        title=title,
        summary=tuple(_summary(ctx)),
        figures=tuple(figures),
        tables=tuple(_tables(ctx)),
        warnings=tuple(_warnings(ctx)),
        missing=tuple(ctx.missing),
    )


def _context(
    profile: Profile,
    result: CalibrationResult | ModelComparison | None,
    views: Sequence[View] | None,
    image: NDArray[Any] | None,
    image_name: str,
    truth: VirtualCamera | Profile | None,
) -> _Context:
    comparison = result if isinstance(result, ModelComparison) else None
    results: dict[str, CalibrationResult] = (
        dict(result.fits) if isinstance(result, ModelComparison) else {}
    )
    if isinstance(result, CalibrationResult):
        results[result.name] = result
    fits = [
        _Fit(k, r.intrinsics, r.model, r, PALETTE[i % len(PALETTE)])
        for i, (k, r) in enumerate(results.items())
    ]
    primary = _matching_fit(profile, fits)
    if primary is None:
        name = str(profile.quality.get("fit") or profile.model.id)
        primary = _Fit(name, profile.intrinsics, profile.model, None, "#000000")
        fits.insert(0, primary)
    if image is not None and (image.ndim not in (2, 3) or image.shape[1::-1] != profile.image_size):
        raise InvalidInputError(
            f"the image is {image.shape[1::-1]} but the profile is for {profile.image_size}"
        )
    view_list = None if views is None else list(views)
    if view_list is not None and primary.result is not None:
        _check_views(view_list, primary.result)
    if isinstance(truth, Profile):
        truth = _camera_of(truth.intrinsics, truth.model, truth.image_size, "truth")
    r_points = primary.result.r_points if primary.result is not None else None
    if r_points is None and isinstance(profile.quality.get("r_points"), int | float):
        r_points = float(profile.quality["r_points"])
    return _Context(
        profile=profile,
        fits=fits,
        primary=primary,
        comparison=comparison,
        views=view_list,
        image=image,
        image_name=image_name,
        truth=truth,
        r_corner=_corner_radius(profile.intrinsics, profile.model, profile.image_size),
        r_points=r_points,
    )


def _matching_fit(profile: Profile, fits: list[_Fit]) -> _Fit | None:
    """The fit the profile was made from: same model, parameters and intrinsics."""
    for fit in sorted(fits, key=lambda f: f.name != profile.quality.get("fit")):
        if fit.model.to_dict() == profile.model.to_dict() and fit.intrinsics == profile.intrinsics:
            return fit
    return None


def _check_views(views: list[View], result: CalibrationResult) -> None:
    names = [v.name for v in views]
    expected = [v.name for v in result.views]
    count = sum(len(v.image_points) for v in views)
    if names != expected or count != result.N:
        raise InvalidInputError(
            f"the views ({len(views)}: {names[:4]}..., {count} points) are not those of the "
            f"result ({len(expected)}: {expected[:4]}..., {result.N} points)"
        )


def _corner_radius(intr: Intrinsics, model: LensModel, size: tuple[int, int]) -> float:
    """Undistorted radius of the farthest image corner (the model's valid radius when a
    corner has no pre-image)."""
    w, h = size
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
    xy, ok = model.undistort(intr.normalized_from_pixels(corners))
    if ok.all():
        return float(np.max(np.hypot(xy[:, 0], xy[:, 1])))
    valid = float(model.valid_radius())
    if math.isfinite(valid):
        return valid
    return float(np.max(np.hypot(*intr.normalized_from_pixels(corners).T)))


# -- figure 1: f(r) ------------------------------------------------------------------


def radial_function(model: LensModel, r: FloatArray) -> FloatArray:
    """f(r) of a model at radii ``r`` (n,): its radial part for radial models, otherwise
    ``|distort(r, 0)| / r`` on the x axis."""
    if isinstance(model, RadialModel):
        return np.asarray(model.radial_function(r), dtype=np.float64)
    xy = np.stack([r, np.zeros_like(r)], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.linalg.norm(model.distort(xy), axis=-1) / r
    return np.where(r > 0, f, 1.0)


def _radial_figure(ctx: _Context) -> Figure:
    fig, (ax, dax) = _figure(4.6, ncols=2, width_ratios=(1.25, 1.0))
    r = np.linspace(0.0, ctx.r_corner, RADIAL_SAMPLES)
    ref_name, ref_K, ref_model = ctx.reference
    # with nothing to compare, the right panel is the lens's own displacement (f_ref = 1)
    compare = ctx.truth is not None or len(ctx.fits) > 1
    f_ref = radial_function(ref_model, r) if compare else np.ones_like(r)
    if ctx.truth is not None:
        ax.plot(r, f_ref, color="black", lw=2.4, alpha=0.35, label="truth")
    for fit in ctx.fits:
        f = radial_function(fit.model, r)
        primary = fit is ctx.primary
        style: dict[str, Any] = {"color": fit.colour, "lw": 1.8 if primary else 1.1}
        label = fit.name + (" (profile)" if primary and len(ctx.fits) > 1 else "")
        ax.plot(r, f, label=label, **style)
        dax.plot(r, ref_K.alpha * r * (f - f_ref), label=fit.name, **style)
    markers = _radial_markers(ctx)
    for a in (ax, dax):
        for value, _, colour, ls in markers:
            a.axvline(value, color=colour, ls=ls, lw=0.9)
        if ctx.r_points is not None and ctx.r_points < ctx.r_corner:
            a.axvspan(ctx.r_points, ctx.r_corner, color="#999999", alpha=0.12, lw=0)
        a.set_xlim(0.0, ctx.r_corner)
        a.set_xlabel("undistorted radius r (normalized)")
        a.grid(alpha=0.3)
    for value, text, colour, _ in markers:
        ax.annotate(
            text,
            (value, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(2, -2),
            textcoords="offset points",
            va="top",
            fontsize=8,
            color=colour,
            rotation=90,
        )
    ax.set_ylabel("f(r) = r_d / r")
    ax.set_title("f(r) per model")
    ax.legend(fontsize=8, loc="lower left")
    caption = (
        f"f(r) over [0, {ctx.r_corner:.4g}], the undistorted radius of the farthest image corner. "
        "Grey: beyond the farthest calibration point, where the model extrapolates. "
    )
    if compare:
        dax.set_ylabel(f"radial displacement minus {ref_name}'s (px)")
        dax.set_title(f"difference from {ref_name}, in pixels (α·r·Δf)")
        caption += (
            f"Right: each model's radial displacement minus that of {ref_name}, in pixels "
            f"(α = {ref_K.alpha:.1f} px)."
        )
    else:
        dax.set_ylabel("radial displacement (px)")
        dax.set_title("how far the lens moves a point, in pixels (α·r·(f − 1))")
        caption += (
            f"Right: the distortion in pixels (α = {ref_K.alpha:.1f} px); negative is barrel."
        )
    return Figure("radial", "1. Radial distortion f(r)", caption, _png(fig))


def _radial_markers(ctx: _Context) -> list[tuple[float, str, str, str]]:
    """``(r, label, colour, line style)`` of the profile's knots, r2, data reach, valid radius."""
    model = ctx.primary.model
    out: list[tuple[float, str, str, str]] = []
    if isinstance(model, RadialModel):
        for i, k in enumerate(model.knots, start=1):
            out.append((float(k), f"r{i}", "#555555", ":"))
    r2 = model.options.get("r2")
    if r2 is not None:
        n = len(model.knots) + 1 if isinstance(model, RadialModel) else 2
        out.append((float(r2), "r2" if n == 2 else f"r{n} = r2", "#555555", "--"))
    if ctx.r_points is not None and (r2 is None or abs(ctx.r_points - float(r2)) > 1e-9):
        out.append((ctx.r_points, "farthest point", "#555555", "--"))
    valid = float(model.valid_radius(ctx.r_corner))
    if valid < ctx.r_corner:
        out.append((valid, "valid radius", "#B00020", "-"))
    return out


# -- figure 2: straight lines -----------------------------------------------------


def _grid_lines(size: tuple[int, int]) -> FloatArray:
    """``(2 GRID_LINES, GRID_SAMPLES, 2)`` horizontal and vertical lines spanning the image
    (the grid of :func:`calib.simulate.straight_lines`)."""
    w, h = size
    t = np.linspace(0.0, 1.0, GRID_SAMPLES)
    lines = []
    for s in np.linspace(0.05, 0.95, GRID_LINES):
        lines.append(np.stack([t * (w - 1), np.full_like(t, s * (h - 1))], axis=1))
        lines.append(np.stack([np.full_like(t, s * (w - 1)), t * (h - 1)], axis=1))
    return np.stack(lines)


def _lines_figure(ctx: _Context) -> Figure:
    ref_name, ref_K, ref_model = ctx.reference
    camera = ctx.truth or _camera_of(ref_K, ref_model, ctx.size)
    ideal = _grid_lines(ctx.size)
    raw = ref_K.pixels_from_normalized(ref_model.distort(ref_K.normalized_from_pixels(ideal)))
    compared = [f for f in ctx.fits if ctx.truth is not None or f is not ctx.primary]
    backs: list[tuple[_Fit, FloatArray, dict[str, float]]] = []
    for fit in compared:
        xy, _ = fit.model.undistort(fit.intrinsics.normalized_from_pixels(raw))
        back = fit.intrinsics.pixels_from_normalized(xy)
        backs.append((fit, back, straight_lines(camera, fit.intrinsics, fit.model)))
    errors = [float(np.nanmax(np.linalg.norm(b - ideal, axis=-1))) for _, b, _ in backs]
    largest = max([e for e in errors if math.isfinite(e)], default=0.0)
    mag = _magnification(largest, ctx.size)
    ncols = max(2, min(4, 1 + len(backs)))
    nrows = math.ceil((1 + len(backs)) / ncols)
    w, h = ctx.size
    fig, axes = _figure(FIG_WIDTH / ncols * h / w * nrows + 0.5, ncols, nrows)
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
        ax.set_title(
            f"{fit.name}\ndeviation {_px(numbers['max_deviation_px'])}, "
            f"bow {_px(numbers['max_bow_px'])}",
            fontsize=9,
        )
    for ax in axes_list:
        _image_axes(ax, ctx.size)
    for ax in axes_list[1 + len(backs) :]:
        ax.set_visible(False)
    if backs:
        caption = (
            f"A grid of straight lines is distorted by {ref_name} and undistorted by each fit "
            f"(its own intrinsics and lens); the error is drawn magnified {_times(mag)}. "
            "Deviation: largest distance from the true line; bow: from the best straight "
            "line through the result (px)."
        )
    else:
        caption = (
            f"The grid of straight lines as the lens ({ref_name}) images it. With the "
            "full result (every fitted model) or the truth, each model's undistortion of it is "
            "drawn too."
        )
    return Figure("lines", "2. Straight lines", caption, _png(fig))


def _camera_of(
    K: Intrinsics, model: LensModel, size: tuple[int, int], name: str = "reference"
) -> VirtualCamera:
    """A lens as the 'true camera' of :func:`calib.simulate.straight_lines` (no poses)."""
    none = np.zeros((0, 3))
    return VirtualCamera(K, model, none, none, none, size, name=name)


# -- figure 3: residuals ------------------------------------------------------------


def _per_view(ctx: _Context) -> list[tuple[str, FloatArray, FloatArray]] | None:
    """``(name, observed (n, 2), residuals (n, 2))`` per view of the profile's fit."""
    res = ctx.primary.result
    if res is None or ctx.views is None:
        return None
    out = []
    start = 0
    for view in ctx.views:
        n = len(view.image_points)
        out.append((view.name, view.image_points, res.residuals[start : start + n]))
        start += n
    return out


def _residual_vectors_figure(ctx: _Context) -> Figure | None:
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
    lengths = np.concatenate([np.linalg.norm(r, axis=1) for _, _, r in per_view])
    largest = float(np.max(lengths))
    mag = _magnification(float(np.percentile(lengths, 90)), ctx.size, share=0.08)
    ncols = min(4, len(shown))
    nrows = math.ceil(len(shown) / ncols)
    fig, axes = _figure((FIG_WIDTH / ncols) * (h / w) * nrows + 0.4 * nrows, ncols, nrows)
    axes_list = list(np.ravel(axes))
    key_px = _round_125(float(np.percentile(lengths, 90)))
    for ax, (name, uv, r) in zip(axes_list, shown, strict=False):
        rms = math.sqrt(float(np.mean(np.sum(r**2, axis=1))))
        ax.scatter(uv[:, 0], uv[:, 1], s=2, color="#888888")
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
        ax.set_title(f"{_short(name)}: RMS {rms:.3g} px", fontsize=9)
        _image_axes(ax, ctx.size)
    for ax in axes_list[len(shown) :]:
        ax.set_visible(False)
    note = (
        f" The {MAX_VIEW_PANELS} views with the largest RMS of {len(per_view)} are shown."
        if len(shown) < len(per_view)
        else ""
    )
    caption = (
        f"Residuals (observed minus predicted) of {ctx.primary.name} at every corner, "
        f"magnified {_times(mag)}; the largest is {largest:.3g} px. Systematic patterns (all "
        "vectors pointing outwards near the edge, swirls) mean the model or the detection is "
        "wrong; a random cloud is noise." + note
    )
    return Figure("residual_vectors", "3a. Residual vectors per view", caption, _png(fig))


def _residual_stats_figure(ctx: _Context) -> Figure | None:
    res = ctx.primary.result
    per_view_rms: dict[str, float] = (
        res.per_view_rms
        if res is not None
        else _number_dict(ctx.profile.quality.get("per_view_rms"))
    )
    if not per_view_rms:
        ctx.missing.append(("Per-view RMS", "the profile records no per-view RMS"))
        return None
    per_view = _per_view(ctx)
    panels = 1 + (res is not None) + (per_view is not None)
    fig, axes = _figure(3.6, ncols=panels)
    axes_list = list(np.ravel(axes))
    bars = axes_list[0]
    names = list(per_view_rms)
    values = np.array([per_view_rms[n] for n in names])
    total = res.rms if res is not None else _number(ctx.profile.quality.get("rms"))
    colour = ctx.primary.colour if ctx.primary.colour != "#000000" else PALETTE[0]
    bars.bar(range(len(names)), values, color=colour)
    if total is not None:
        bars.axhline(total, color="black", lw=1.0, ls="--", label=f"overall {total:.3g} px")
        bars.legend(fontsize=8)
    bars.set_xticks(range(len(names)))
    bars.set_xticklabels(
        [_short(n) for n in names], rotation=60 if len(names) > 6 else 0, ha="right", fontsize=7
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
        uv = np.concatenate([p for _, p, _ in per_view])
        r = np.concatenate([q for _, _, q in per_view])
        dist = np.hypot(uv[:, 0] - K.u0, uv[:, 1] - K.v0)
        mag = np.linalg.norm(r, axis=1)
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
        radial.set_xlabel("distance from the principal point (px)")
        radial.set_ylabel("|residual| (px)")
        radial.set_title("residuals against radius")
        radial.grid(alpha=0.3)
        caption += (
            " Right: residual length against the distance from the principal point; a rising "
            "RMS curve means the model bends away from the lens towards the edge."
        )
    return Figure("residual_stats", "3b. Residual statistics", caption, _png(fig))


# -- figure 4: coverage ----------------------------------------------------------------


def _coverage_figure(ctx: _Context) -> Figure | None:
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
    fig, (ax,) = _figure(7.5 * h / w + 0.6, ncols=1, width=8.5)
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
    if ctx.r_points is not None:
        curve = _radius_curve(K, model, ctx.r_points)
        ax.plot(curve[:, 0], curve[:, 1], color="#555555", lw=1.4, label="farthest point's radius")
        reach = (
            f" Outside the solid grey curve (the radius of the farthest calibration point, "
            f"{100 * ctx.r_points / ctx.r_corner:.0f}% of the corner radius) the model "
            "extrapolates."
        )
    valid = float(model.valid_radius(ctx.r_corner))
    if valid < ctx.r_corner:
        curve = _radius_curve(K, model, valid)
        ax.plot(curve[:, 0], curve[:, 1], color="#B00020", lw=1.4, label="valid radius")
        reach += " Red: the valid radius; beyond it the model is not usable."
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="lower right")
    _image_axes(ax, ctx.size)
    ax.set_title(
        f"{len(uv)} corners in {len(ctx.views)} views; {100 * covered:.0f}% of the "
        f"{nx}x{ny} cells have data"
    )
    caption = (
        "Where the calibration has data: every corner (one colour per view), corners per cell, "
        "and their convex hull (dashed)." + reach
    )
    return Figure("coverage", "4. Corner coverage", caption, _png(fig))


def _radius_curve(K: Intrinsics, model: LensModel, r: float, samples: int = 361) -> FloatArray:
    """The pixels ``(samples, 2)`` of the undistorted circle of radius ``r``."""
    t = np.linspace(0.0, 2.0 * math.pi, samples)
    xy = r * np.stack([np.cos(t), np.sin(t)], axis=1)
    return K.pixels_from_normalized(model.distort(xy))


# -- figure 6: one image before and after -----------------------------------------------


def _image_figure(ctx: _Context) -> Figure | None:
    if ctx.image is None:
        ctx.missing.append(("Before/after image", "needs one calibration image"))
        return None
    K, model = ctx.primary.intrinsics, ctx.primary.model
    image = ctx.image
    if image.dtype != np.uint8:
        image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    after = undistort_image(image, K, model)
    fig, (before_ax, after_ax) = _figure(FIG_WIDTH / 2 * image.shape[0] / image.shape[1] + 0.6)
    cmap = "gray" if image.ndim == 2 else None
    shown = image if image.ndim == 2 else image[..., ::-1]
    before_ax.imshow(shown, cmap=cmap, vmin=0, vmax=255)
    after_ax.imshow(after if after.ndim == 2 else after[..., ::-1], cmap=cmap, vmin=0, vmax=255)
    view = next((v for v in ctx.views or [] if v.name == ctx.image_name), None)
    caption = (
        f"{_short(ctx.image_name) or 'A calibration image'} as taken (left) and undistorted by "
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
    return Figure("image", "6. Before and after undistortion", caption, _png(fig))


def _board_rows(view: View) -> list[NDArray[np.int64]]:
    """Indices of the points of each target row and column (equal Y or X, >= 3 points),
    ordered along it."""
    obj = view.object_points
    rows = []
    for axis in (1, 0):
        for value in np.unique(np.round(obj[:, axis], 9)):
            idx = np.flatnonzero(np.isclose(obj[:, axis], value, atol=1e-9))
            if len(idx) >= 3:
                rows.append(idx[np.argsort(obj[idx, 1 - axis])])
    return rows


def _short(name: str, limit: int = 28) -> str:
    """A view or image name for a plot label: its file name, cut to ``limit`` characters."""
    base = name.replace("\\", "/").rsplit("/", 1)[-1]
    return base if len(base) <= limit else base[: limit - 1] + "…"


def _bow(points: FloatArray) -> float:
    """Largest distance of ``points`` (n, 2) from their best straight line."""
    finite = points[np.isfinite(points).all(axis=1)]
    if len(finite) < 3:
        return math.nan
    centred = finite - finite.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return float(np.max(np.abs(centred @ vt[1])))


# -- figure 5: tables, and the summary ----------------------------------------------------


def _summary(ctx: _Context) -> list[tuple[str, str]]:
    p, q = ctx.profile, ctx.profile.quality
    K = p.intrinsics
    rows = [
        ("model", _model_text(ctx.primary.name, p.model)),
        ("image size", f"{p.width} x {p.height}"),
        (
            "intrinsics",
            f"α {K.alpha:.3f}, β {K.beta:.3f}, γ {K.gamma:.4f}, u0 {K.u0:.3f}, v0 {K.v0:.3f}",
        ),
        ("parameters", ", ".join(f"{n} {v:.6g}" for n, v in p.model.params.items())),
    ]
    res = ctx.primary.result
    rms = res.rms if res is not None else _number(q.get("rms"))
    if rms is not None:
        n = res.N if res is not None else q.get("N")
        views = len(res.views) if res is not None else len(_number_dict(q.get("per_view_rms")))
        rows.append(("RMS", f"{rms:.4f} px over {n} points in {views} views"))
    valid = float(p.model.valid_radius(ctx.r_corner))
    rows.append(
        (
            "valid radius",
            "to the image corners"
            if valid >= ctx.r_corner
            else f"{valid:.4g} (corners at {ctx.r_corner:.4g})",
        )
    )
    if ctx.r_points is not None:
        rows.append(
            ("data reach", f"{100 * ctx.r_points / ctx.r_corner:.0f}% of the corner radius")
        )
    if res is not None:
        c = res.convergence
        rows.append(
            (
                "optimiser",
                f"{'converged' if c.success else 'NOT converged'}: {c.message} "
                f"({c.nfev} evaluations, {c.seconds:.2f} s)",
            )
        )
    return rows


def _model_text(name: str, model: LensModel) -> str:
    """``"piecewise-3 (piecewise: segments 3, r2 0.5237)"``."""
    options = ", ".join(
        f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}" for k, v in model.options.items()
    )
    detail = f"{model.id}: {options}" if options else model.id
    return name if detail == name else f"{name} ({detail})"


def _warnings(ctx: _Context) -> list[str]:
    out = []
    model = ctx.primary.model
    valid = float(model.valid_radius(ctx.r_corner))
    if valid < ctx.r_corner:
        out.append(
            f"r·f(r) stops increasing at r = {valid:.4g}, inside the image (corner radius "
            f"{ctx.r_corner:.4g}): pixels beyond it have no valid undistortion."
        )
    res = ctx.primary.result
    if res is None and any(f.result is not None for f in ctx.fits):
        out.append(
            "The result given holds no fit equal to the profile (model, parameters, intrinsics): "
            "it is drawn beside the profile, but the residuals shown cannot be the profile's."
        )
    if res is not None and not res.convergence.success:
        out.append(f"The optimiser did not converge: {res.convergence.message}")
    if ctx.r_points is not None and ctx.r_points < 0.7 * ctx.r_corner:
        out.append(
            f"The calibration points reach only {100 * ctx.r_points / ctx.r_corner:.0f}% of the "
            "corner radius: the outer image is extrapolated. Add views with the board near the "
            "corners."
        )
    if res is not None and len(res.views) > 1:
        rms = np.array([v.rms for v in res.views])
        worst = int(np.argmax(rms))
        if rms[worst] > 3.0 * float(np.median(rms)):
            out.append(
                f"View {res.views[worst].name} has an RMS of {rms[worst]:.3g} px, over three "
                "times the median: check its detection."
            )
    return out


def _tables(ctx: _Context) -> list[tuple[str, str]]:
    tables = [("Model selection", _selection_table(ctx))]
    std = _std_table(ctx)
    if std:
        tables.append(("Parameters and standard deviations", std))
    return tables


def _selection_table(ctx: _Context) -> str:
    sel = ctx.comparison.selection if ctx.comparison is not None else {}
    head = ["fit", "p", "N", "J (px²)", "RMS (px)", "GAIC", "GMDL", "chosen by"]
    rows = []
    for fit in ctx.fits:
        res = fit.result
        q = ctx.profile.quality if res is None else {}
        chosen = [k.upper() for k in ("gaic", "gmdl") if sel.get(k) == fit.name]
        if sel.get("auto") == fit.name:
            chosen.append("auto")
        if fit is ctx.primary:
            chosen.append("profile")
        cells = [
            f'<span class="swatch" style="background:{fit.colour}"></span>{html.escape(fit.name)}',
            str(res.p if res is not None else len(fit.model.param_names)),
            str(res.N if res is not None else q.get("N", "–")),
            _cell(res.J if res is not None else q.get("J"), ".4f"),
            _cell(res.rms if res is not None else q.get("rms"), ".5f"),
            _cell(res.gaic if res is not None else q.get("gaic"), ".4f"),
            _cell(res.gmdl if res is not None else q.get("gmdl"), ".4f"),
            ", ".join(chosen) or "",
        ]
        best = fit.name in (sel.get("gaic"), sel.get("auto"))
        rows.append((cells, best))
    body = "".join(
        ('<tr class="winner">' if best else "<tr>")
        + "".join(f"<td>{c}</td>" for c in cells)
        + "</tr>"
        for cells, best in rows
    )
    failed = ctx.comparison.failed if ctx.comparison is not None else {}
    for key, reason in failed.items():
        body += (
            f'<tr class="failed"><td>{html.escape(key)}</td>'
            f'<td colspan="7">failed: {html.escape(reason)}</td></tr>'
        )
    table = (
        "<table><thead><tr>"
        + "".join(f"<th>{h}</th>" for h in head)
        + f"</tr></thead><tbody>{body}</tbody></table>"
    )
    if sel:
        table += (
            f'<p class="note">Noise ε² = {float(sel["eps2"]):.5g} px² estimated from '
            f"{html.escape(str(sel['reference']))}; L = {float(sel['L']):.0f} px. Smaller GAIC and "
            "GMDL are better; <em>auto</em> is the GAIC winner among models with a closed-form "
            "inverse.</p>"
        )
    else:
        table += (
            '<p class="note">One model was fitted: GAIC and GMDL compare models, so they '
            "need a calibration with <code>model=all</code> or <code>auto</code>.</p>"
        )
    return table


def _std_table(ctx: _Context) -> str:
    """One row per fit: every intrinsic and distortion parameter as ``value ± std``."""
    fits = [(f, f.result.std) for f in ctx.fits if f.result is not None]
    if not fits:
        profile_std = _number_dict(ctx.profile.quality.get("std"))
        if not profile_std:
            return ""
        fits = [(ctx.primary, profile_std)]
    intrinsic_names = tuple(ctx.primary.intrinsics.to_dict())
    head = "".join(f"<th>{n}</th>" for n in ("fit", *intrinsic_names, "distortion"))
    rows = []
    for fit, std in fits:
        intr = fit.intrinsics.to_dict()
        cells = [_with_std(intr[n], std.get(n)) for n in intrinsic_names]
        dist = "<br>".join(
            f"{html.escape(n)} {_with_std(v, std.get(n))}" for n, v in fit.model.params.items()
        )
        r2 = fit.model.options.get("r2")
        if r2 is not None:
            dist += f"<br>r2 {float(r2):.6g} (from the points)"
        rows.append(
            f'<tr><td><span class="swatch" style="background:{fit.colour}"></span>'
            f"{html.escape(fit.name)}</td>"
            + "".join(f"<td>{c}</td>" for c in cells)
            + f'<td class="dist">{dist}</td></tr>'
        )
    return (
        f'<table class="std"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'
        '<p class="note">Standard deviations from σ²(JᵀJ)⁻¹ at the optimum, σ² the residual '
        "variance per coordinate.</p>"
    )


def _with_std(value: float, std: float | None) -> str:
    """``value ± std`` with the value rounded one digit past the std's second significant one."""
    if std is None or not (math.isfinite(std) and std > 0):
        return f"{value:.6g}"
    decimals = max(0, 2 - math.floor(math.log10(std)))
    return f"{value:.{decimals}f} ± {std:.2g}"


def _cell(value: Any, fmt: str) -> str:
    number = _number(value)
    return "–" if number is None else format(number, fmt)


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def _number_dict(value: Any) -> dict[str, float]:
    if not isinstance(value, dict):
        return {}
    return {str(k): n for k, v in value.items() if (n := _number(v)) is not None}


# -- drawing helpers --------------------------------------------------------------------


def _figure(
    height: float,
    ncols: int = 2,
    nrows: int = 1,
    width_ratios: Sequence[float] | None = None,
    width: float = FIG_WIDTH,
) -> tuple[MplFigure, Any]:
    """A figure (Agg, no pyplot) of ``nrows x ncols`` axes: ``(figure, flat axes array)``."""
    from matplotlib.figure import Figure as MplFigure

    fig = MplFigure(figsize=(width, max(height, 2.0)), dpi=DPI, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, width_ratios=width_ratios)
    return fig, axes.ravel()


def _png(fig: MplFigure) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def _image_axes(ax: Axes, size: tuple[int, int]) -> None:
    """Pixel axes of an image: y down, equal aspect, the image frame drawn."""
    w, h = size
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)


def _magnification(
    largest_px: float, size: tuple[int, int], share: float = MAGNIFIED_SHARE
) -> float:
    """A 1-2-5 factor that makes an error of ``largest_px`` span ``share`` of the diagonal."""
    if not (largest_px > 0 and math.isfinite(largest_px)):
        return 1.0
    return max(1.0, _round_125(share * math.hypot(*size) / largest_px))


def _round_125(value: float) -> float:
    """The largest of 1, 2, 5 times a power of ten that is <= ``value`` (1 for 0)."""
    if not (value > 0 and math.isfinite(value)):
        return 1.0
    exponent = math.floor(math.log10(value))
    mantissa = max(m for m in (1, 2, 5) if m * 10.0**exponent <= value * (1 + 1e-12))
    return float(mantissa * 10.0**exponent)


def _times(mag: float) -> str:
    return f"×{mag:,.0f}" if mag >= 1 else f"×{mag:g}"


def _px(value: float) -> str:
    return "n/a" if not math.isfinite(value) else f"{value:.3g} px"


# -- HTML ------------------------------------------------------------------------------

_CSS = """
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; color: #1b1b1b;
       margin: 0 auto; max-width: 1140px; padding: 16px 20px 48px; background: #fff; }
h1 { font-size: 22px; margin: 4px 0 2px; }
h2 { font-size: 17px; margin: 28px 0 6px; border-bottom: 1px solid #ddd; padding-bottom: 3px; }
.sub { color: #666; margin: 0 0 12px; }
table { border-collapse: collapse; margin: 6px 0; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #d8d8d8; padding: 3px 9px; text-align: right; }
th { background: #f3f4f6; }
td:first-child, th:first-child { text-align: left; }
table.summary td:first-child { font-weight: 600; background: #f8f9fa; }
table.summary td { text-align: left; }
td.dist, table.std th:last-child { text-align: left; white-space: nowrap; }
tr.winner td { background: #eef7ee; }
tr.failed td { color: #8a1c1c; text-align: left; }
.swatch { display: inline-block; width: 10px; height: 10px; margin-right: 6px; border-radius: 2px; }
figure { margin: 8px 0 18px; }
figure img { max-width: 100%; height: auto; border: 1px solid #e4e4e4; }
figcaption, .note { color: #444; font-size: 13px; max-width: 980px; }
.warnings { background: #fff4e5; border-left: 4px solid #e69f00; padding: 8px 14px; margin: 12px 0; }
.ok { background: #eef7ee; border-left: 4px solid #009e73; padding: 8px 14px; margin: 12px 0; }
.missing { color: #666; }
nav a { margin-right: 12px; }
"""


def _render_html(report: Report) -> str:
    e = html.escape
    summary = "".join(f"<tr><td>{e(k)}</td><td>{e(v)}</td></tr>" for k, v in report.summary)
    if report.warnings:
        checks = (
            '<div class="warnings"><strong>Check before use:</strong><ul>'
            + "".join(f"<li>{e(w)}</li>" for w in report.warnings)
            + "</ul></div>"
        )
    else:
        checks = (
            '<div class="ok">No warnings: the model is valid to the image corners, the optimiser '
            "converged and no view stands out.</div>"
        )
    # the tables are item 5: after the coverage, before the image
    before = [f for f in report.figures if f.key != "image"]
    after = [f for f in report.figures if f.key == "image"]
    nav = "".join(f'<a href="#{f.key}">{e(f.title)}</a>' for f in before)
    nav += '<a href="#tables">5. Tables</a>'
    nav += "".join(f'<a href="#{f.key}">{e(f.title)}</a>' for f in after)
    sections = [
        f'<section id="{f.key}"><h2>{e(f.title)}</h2><figure><img alt="{e(f.title)}" '
        f'src="data:image/png;base64,{base64.b64encode(f.png).decode("ascii")}">'
        f"<figcaption>{e(f.caption)}</figcaption></figure></section>"
        for f in [*before, *after]
    ]
    tables = "".join(f"<h3>{e(t)}</h3>{body}" for t, body in report.tables)
    sections.insert(
        len(before),
        '<section id="tables"><h2>5. Model selection and parameter uncertainty</h2>'
        f"{tables}</section>",
    )
    missing = ""
    if report.missing:
        missing = (
            '<h2>Not drawn</h2><ul class="missing">'
            + "".join(f"<li>{e(what)}: {e(why)}.</li>" for what, why in report.missing)
            + "</ul>"
        )
    return (
        "<!DOCTYPE html>\n"
        f'<html lang="en"><head><meta charset="utf-8"><title>{e(report.title)}</title>'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        '<link rel="icon" href="data:,">'
        f"<style>{_CSS}</style></head><body>"
        f"<h1>{e(report.title)}</h1>"
        '<p class="sub">Calibration report: the pictures to look at before trusting the '
        "profile.</p>"
        f'<table class="summary">{summary}</table>{checks}<nav>{nav}</nav>'
        f"{''.join(sections)}"
        f"{missing}</body></html>\n"
    )
