"""The report's figure of the residuals' structure: where the corners are worse.

It draws what :mod:`calib.calibration.structure` measures and the quality gate
names (``border_structure``, ``radial_structure``, ``row_column_structure``), over
all corners of the profile's fit, rejected ones too: the RMS of the boards' border
corners against the inner ones and of the outer third of the image radius against
the rest, and the mean residual of each board row and column (the largest and the
median over the views) against the gate's threshold.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from calib.calibration.gate import QualityPolicy
from calib.calibration.structure import Line, border_mask, line_offsets, outer_mask
from calib.report.axes import new_figure, png_bytes, px_label
from calib.report.context import Context
from calib.report.document import Figure

#: The gate's checks this figure shows.
STRUCTURE_CHECKS = ("border_structure", "radial_structure", "row_column_structure")


def structure_figure(ctx: Context) -> Figure | None:
    """The residual-structure figure, or None (and why, in ``ctx.missing``)."""
    res = ctx.primary.result
    if res is None or ctx.views is None or not len(res.residuals):
        ctx.missing.append(
            (
                "Residual structure",
                "needs the full result and its correspondences (the calibration images or "
                "points file)",
            )
        )
        return None
    obj = np.concatenate([v.object_points for v in ctx.views])
    uv = np.concatenate([v.image_points for v in ctx.views])
    starts = res.view_starts
    sq = np.sum(res.residuals**2, axis=1)
    rms_all = math.sqrt(float(np.mean(sq)))
    border = border_mask(obj, starts)
    outer = outer_mask(uv, (res.intrinsics.u0, res.intrinsics.v0))
    lines = line_offsets(res.residuals, obj, starts)
    fig, (groups, rows, cols) = new_figure(3.4, ncols=3, width_ratios=(0.8, 1.0, 1.0))
    labels = ["border", "inner", "outer third\nof radius", "inner two\nthirds"]
    masks = [border, ~border, outer, ~outer]
    values = [math.sqrt(float(np.mean(sq[m]))) if m.any() else 0.0 for m in masks]
    groups.bar(range(4), values, color=["#D55E00", "#0072B2", "#D55E00", "#0072B2"])
    groups.set_xticks(range(4))
    groups.set_xticklabels(labels, fontsize=7)
    groups.set_ylabel("RMS over all corners (px)")
    groups.set_title("board border, image radius", fontsize=9)
    groups.grid(axis="y", alpha=0.3)
    # the gate's line threshold in px, against the RMS of all corners (the RMS of the
    # corners outside a line, which the gate uses, differs little from it)
    level = QualityPolicy().warn_line_offset_ratio * rms_all
    for ax, kind in ((rows, "row"), (cols, "column")):
        _line_panel(ax, [ln for ln in lines if ln.kind == kind], kind, level)
    png = png_bytes(fig)
    fired = [
        f"{r.check} ({r.value:.2f} > {r.threshold:g})"
        for r in (res.verdict.reasons if res.verdict is not None else ())
        if r.check in STRUCTURE_CHECKS
    ]
    worst = max(lines, key=lambda ln: ln.offset, default=None)
    caption = (
        "Where the residuals are worse, over all corners (rejected ones too): left, the RMS "
        f"of the boards' border corners ({px_label(values[0])}) against the inner ones "
        f"({px_label(values[1])}) and of the outer third of the image radius "
        f"({px_label(values[2])}) against the rest ({px_label(values[3])}); middle and "
        "right, the length of the mean residual of each board row and column of a view "
        "(bar: the largest over the views, dot: the median). Noise averages out along a "
        "line, an offset does not; dashed: the gate's threshold "
        f"({QualityPolicy().warn_line_offset_ratio:g}x the RMS, {px_label(level)})."
        + (f" Largest: {worst.label}, {px_label(worst.offset)}." if worst else "")
        + (
            " The gate names: " + ", ".join(fired) + "."
            if fired
            else " The gate names no structure."
        )
    )
    return Figure("residual_structure", "3c. Residual structure", caption, png)


def _line_panel(ax: Any, lines: list[Line], kind: str, level: float) -> None:
    by_index: dict[int, list[float]] = {}
    for ln in lines:
        by_index.setdefault(ln.index, []).append(ln.offset)
    index = sorted(by_index)
    if index:
        ax.bar([i + 1 for i in index], [max(by_index[i]) for i in index], color="#009E73")
        ax.plot(
            [i + 1 for i in index],
            [float(np.median(by_index[i])) for i in index],
            "o",
            color="black",
            ms=3,
        )
    ax.axhline(level, color="#D55E00", lw=1.0, ls="--")
    ax.set_xlabel(f"board {kind}", fontsize=8)
    ax.set_ylabel("mean residual (px)", fontsize=8)
    ax.set_title(f"per board {kind}", fontsize=9)
    ax.tick_params(labelsize=7)
    ax.grid(axis="y", alpha=0.3)
