"""Structure in a fit's residuals: where corners are worse, and where rejection falls.

Residuals of a good fit are noise: no part of the board or of the image is worse
than another. Four measures, over *all* corners (rejected ones too, since
rejection must not hide structure), each the RMS of one group over the RMS of
the rest:

* ``border`` -- the corners on a board's outer rows and columns (per view, the
  extreme board coordinates) against the inner ones: the detector at the board's
  edge, a bent board;
* ``radial`` -- the corners in the outer third of the image radius (from the
  principal point, of the farthest corner) against the inner two thirds: a lens
  the model cannot follow;
* ``line`` -- per view, each board row and each board column (corners sharing a
  board coordinate) of at least :data:`LINE_MIN_CORNERS` corners: the length of
  its mean residual vector over the RMS of all corners outside it; the largest.
  Noise averages out along a line (its mean shrinks as 1/sqrt(n)), an offset does
  not: a row of a bent or misprinted board, a detector that slips along one edge,
  a line of corners matched to the wrong row. With pure noise it stays near
  ``R / sqrt(2 n)`` for a line of n corners (R of a Rayleigh law: about 0.5 for the
  simulator's 16-corner lines); measured on the real data: 4.6 on OpenCV's left and
  right boards (one view's first column displaced by 1.1 px), 2.3 on Zhang's data
  (one row of 16 corners displaced by about 0.8 px);
* ``rejected_on_border`` -- the share of rejected corners on a board's border,
  beside the border's share of all corners: rejection that removes one kind of
  corner is systematic, not a set of detection errors.

The quality gate (:mod:`calib.calibration.gate`) names them ``border_structure``,
``radial_structure``, ``row_column_structure`` and ``systematic_rejection``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray

LINE_MIN_CORNERS = 5
"""Board rows and columns with fewer corners are not measured (their mean is noise)."""


@dataclass(frozen=True)
class Structure:
    """The measures of the module docstring (NaN where a group is empty).

    Attributes:
        border_ratio: RMS of border corners / RMS of inner corners.
        radial_ratio: RMS in the outer third of the radius / RMS inside it.
        rejected: how many corners were rejected.
        rejected_on_border: share of those on a board's border.
        border_share: share of all corners on a board's border.
        line_ratio: the largest mean residual of a board row or column (per view)
            over the RMS of the corners outside it.
        line: which line that is (``"view 3, row 6 of 6"``), "" without one.
    """

    border_ratio: float
    radial_ratio: float
    rejected: int
    rejected_on_border: float
    border_share: float
    line_ratio: float = math.nan
    line: str = ""


def border_mask(object_points: FloatArray, starts: NDArray[np.int64]) -> NDArray[np.bool_]:
    """``(N,)`` True for corners on their view's outer board rows or columns."""
    obj = np.asarray(object_points, dtype=np.float64)
    out = np.zeros(len(obj), dtype=bool)
    for a, b in itertools.pairwise(starts):
        X = obj[a:b, :2]
        if not len(X):
            continue
        lo, hi = X.min(axis=0), X.max(axis=0)
        tol = 1e-9 * max(float(np.max(hi - lo)), 1.0)
        out[a:b] = np.any((np.abs(X - lo) <= tol) | (np.abs(X - hi) <= tol), axis=1)
    return out


@dataclass(frozen=True)
class Line:
    """One board row or column of one view (see :func:`line_offsets`).

    Attributes:
        view: the view, 0-based.
        kind: ``"row"`` (corners of one board y) or ``"column"`` (one board x).
        index: its index among the view's lines of that kind, by board coordinate.
        lines: how many lines of that kind the view has.
        corners: its number of corners.
        offset: the length of its mean residual vector, px.
        rms: the RMS of its residuals, px.
    """

    view: int
    kind: str
    index: int
    lines: int
    corners: int
    offset: float
    rms: float

    @property
    def label(self) -> str:
        """``"view 3, row 6 of 6"`` (1-based)."""
        return f"view {self.view + 1}, {self.kind} {self.index + 1} of {self.lines}"


def line_offsets(
    residuals: FloatArray, object_points: FloatArray, starts: NDArray[np.int64]
) -> list[Line]:
    """Each board row and column of each view with at least :data:`LINE_MIN_CORNERS` corners."""
    res = np.asarray(residuals, dtype=np.float64)
    obj = np.asarray(object_points, dtype=np.float64)
    out = []
    for view, (a, b) in enumerate(itertools.pairwise(starts)):
        for axis, kind in ((1, "row"), (0, "column")):
            coord = obj[a:b, axis]
            if not len(coord):
                continue
            tol = 1e-6 * max(float(np.ptp(coord)), 1.0)
            values, inverse = np.unique(np.round(coord / tol).astype(np.int64), return_inverse=True)
            for index in range(len(values)):
                r = res[a:b][inverse == index]
                if len(r) < LINE_MIN_CORNERS:
                    continue
                offset = float(np.hypot(*r.mean(axis=0)))
                rms = math.sqrt(float(np.mean(np.sum(r**2, axis=1))))
                out.append(Line(view, kind, index, len(values), len(r), offset, rms))
    return out


def _worst_line(
    residuals: FloatArray, object_points: FloatArray, starts: NDArray[np.int64]
) -> tuple[float, str]:
    """The largest line offset over the RMS of the corners outside the line, and its label."""
    sq = np.sum(np.asarray(residuals, dtype=np.float64) ** 2, axis=1)
    total, n = float(sq.sum()), len(sq)
    worst, label = math.nan, ""
    for line in line_offsets(residuals, object_points, starts):
        if n <= line.corners:
            continue
        rest = math.sqrt(max(total - line.corners * line.rms**2, 0.0) / (n - line.corners))
        ratio = line.offset / max(rest, 1e-300)
        if not ratio <= worst:  # NaN at first
            worst, label = ratio, line.label
    return worst, label


def outer_mask(image_points: FloatArray, principal_point: tuple[float, float]) -> NDArray[np.bool_]:
    """``(N,)`` True for corners in the outer third of the radius (of the farthest corner)."""
    radius = np.hypot(*(np.asarray(image_points, dtype=np.float64) - principal_point).T)
    limit = (2.0 / 3.0) * float(radius.max()) if len(radius) else 0.0
    return np.asarray(radius > limit, dtype=bool)


def _ratio(sq: FloatArray, group: NDArray[np.bool_]) -> float:
    if not group.any() or group.all():
        return math.nan
    return math.sqrt(float(np.mean(sq[group])) / max(float(np.mean(sq[~group])), 1e-300))


def measure(
    residuals: FloatArray,
    image_points: FloatArray,
    object_points: FloatArray,
    starts: NDArray[np.int64],
    outlier: NDArray[np.bool_],
    principal_point: tuple[float, float],
) -> Structure:
    """The :class:`Structure` of a fit's per-point arrays (views concatenated)."""
    res = np.asarray(residuals, dtype=np.float64)
    sq = np.sum(res**2, axis=1)
    border = border_mask(object_points, starts)
    outer = outer_mask(image_points, principal_point)
    flagged = np.asarray(outlier, dtype=bool)
    n_out = int(flagged.sum())
    return Structure(
        _ratio(sq, border),
        _ratio(sq, outer),
        n_out,
        float(np.mean(border[flagged])) if n_out else math.nan,
        float(np.mean(border)) if len(border) else math.nan,
        *_worst_line(res, object_points, starts),
    )
