"""Drawing helpers shared by the report's figures: figures, PNGs, image axes, heatmaps, labels."""

from __future__ import annotations

import io
import math
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure as MplFigure


#: Grid columns of the uncertainty and difference heatmaps (rows follow the aspect).
#: Resolution of the PNG figures (dots per inch of matplotlib's inches).
DPI = 110
#: Width of every figure in inches (the page shows it at most 1100 px wide).
FIG_WIDTH = 11.0
#: The magnified error of a picture spans about this share of the image diagonal.
MAGNIFIED_SHARE = 0.04

#: Matplotlib is not thread-safe (its font cache and text layout are shared), so
#: reports made in several threads (the service's thread pool) draw one at a time.
DRAWING = threading.Lock()

HEATMAP_COLUMNS = 64


def short_name(name: str, limit: int = 28) -> str:
    """A view or image name for a plot label: its file name, cut to ``limit`` characters."""
    base = name.replace("\\", "/").rsplit("/", 1)[-1]
    return base if len(base) <= limit else base[: limit - 1] + "…"


def heatmap_grid(size: tuple[int, int]) -> tuple[int, int]:
    """``(columns, rows)`` of a heatmap grid over an image of ``size``."""
    w, h = size
    return HEATMAP_COLUMNS, max(2, round(HEATMAP_COLUMNS * h / w))


#: The lowest top of a heatmap's colour scale (px): below a hundredth of a pixel everything is
#: one colour, so two identical calibrations do not draw rings of 1e-13 px rounding noise.
SCALE_FLOOR_PX = 0.01


def colour_top(values: FloatArray, focus: NDArray[np.bool_] | None = None) -> float:
    """The top of a heatmap's linear colour scale (px), from 0.

    The largest finite value where ``focus`` is set (the region the data cover: the image
    corners, extrapolated, would otherwise take the whole scale and leave the data region one
    colour), or over every value without a focus; at least :data:`SCALE_FLOOR_PX`.
    """
    finite = np.isfinite(values)
    inside = finite & focus if focus is not None and (finite & focus).any() else finite
    top = float(np.max(values[inside])) if inside.any() else 0.0
    return max(top, SCALE_FLOOR_PX)


def heatmap(
    ax: Axes,
    values: FloatArray,
    size: tuple[int, int],
    cmap: str,
    focus: NDArray[np.bool_] | None = None,
) -> Any:
    """Draw ``values`` ``(R, C)`` over the image's pixel axes; NaN left blank.

    The values lie on a grid spanning the image (pixel centres (0, 0) to
    (w - 1, h - 1)). The colour scale runs from 0 to :func:`colour_top` of ``focus``;
    values above it saturate (:func:`colour_bar` draws the arrow that says so).
    """
    w, h = size
    rows, cols = values.shape
    du, dv = (w - 1) / (cols - 1) / 2, (h - 1) / (rows - 1) / 2
    im = ax.imshow(
        np.ma.masked_invalid(values),
        extent=(-du, w - 1 + du, h - 1 + dv, -dv),
        cmap=cmap,
        interpolation="bilinear",
        vmin=0.0,
        vmax=colour_top(values, focus),
    )
    image_axes(ax, size)
    return im


def colour_bar(fig: Any, ax: Axes, im: Any, values: FloatArray, label: str) -> None:
    """The heatmap's colour bar, with an arrow when values beyond its top saturate."""
    beyond = bool(np.nanmax(values, initial=0.0) > im.norm.vmax)
    extra = " (beyond the arrow: brighter values saturate)" if beyond else ""
    fig.colorbar(
        im,
        ax=ax,
        fraction=0.035,
        pad=0.02,
        label=label + extra,
        extend="max" if beyond else "neither",
    )


def outline(ax: Axes, polygon: FloatArray, label: str) -> None:
    """Draw the closed ``polygon`` ``(N, 2)`` dashed, black on white, under ``label``."""
    closed = np.vstack([polygon, polygon[:1]])
    ax.plot(closed[:, 0], closed[:, 1], color="white", lw=2.2)
    ax.plot(closed[:, 0], closed[:, 1], color="black", lw=1.0, ls="--", label=label)


def new_figure(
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


def png_bytes(fig: MplFigure) -> bytes:
    """The figure rendered as PNG (Agg, at :data:`DPI`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def image_axes(ax: Axes, size: tuple[int, int]) -> None:
    """Pixel axes of an image: y down, equal aspect, the image frame drawn."""
    w, h = size
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)


def magnification(
    largest_px: float, size: tuple[int, int], share: float = MAGNIFIED_SHARE
) -> float:
    """A 1-2-5 factor that makes an error of ``largest_px`` span ``share`` of the diagonal."""
    if not (largest_px > 0 and math.isfinite(largest_px)):
        return 1.0
    return max(1.0, round_125(share * math.hypot(*size) / largest_px))


def round_125(value: float) -> float:
    """The largest of 1, 2, 5 times a power of ten that is <= ``value`` (1 for 0)."""
    if not (value > 0 and math.isfinite(value)):
        return 1.0
    exponent = math.floor(math.log10(value))
    mantissa = max(m for m in (1, 2, 5) if m * 10.0**exponent <= value * (1 + 1e-12))
    return float(mantissa * 10.0**exponent)


def times_label(mag: float) -> str:
    """A magnification as text: ``×1,000``, or ``×0.5`` below 1."""
    return f"×{mag:,.0f}" if mag >= 1 else f"×{mag:g}"


def px_label(value: float) -> str:
    """A length in pixels to 3 significant digits, ``n/a`` when not finite."""
    return "n/a" if not math.isfinite(value) else f"{value:.3g} px"
