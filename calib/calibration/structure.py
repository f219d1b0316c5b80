"""Structure in a fit's residuals: where corners are worse, and where rejection falls.

Residuals of a good fit are noise: no part of the board or of the image is worse
than another. Three measures, over *all* corners (rejected ones too, since
rejection must not hide structure), each the RMS of one group over the RMS of
the rest:

* ``border`` -- the corners on a board's outer rows and columns (per view, the
  extreme board coordinates) against the inner ones: the detector at the board's
  edge, a bent board;
* ``radial`` -- the corners in the outer third of the image radius (from the
  principal point, of the farthest corner) against the inner two thirds: a lens
  the model cannot follow;
* ``rejected_on_border`` -- the share of rejected corners on a board's border,
  beside the border's share of all corners: rejection that removes one kind of
  corner is systematic, not a set of detection errors.

The quality gate (:mod:`calib.calibration.gate`) names them ``border_structure``,
``radial_structure`` and ``systematic_rejection``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray


@dataclass(frozen=True)
class Structure:
    """The measures of the module docstring (NaN where a group is empty).

    Attributes:
        border_ratio: RMS of border corners / RMS of inner corners.
        radial_ratio: RMS in the outer third of the radius / RMS inside it.
        rejected: how many corners were rejected.
        rejected_on_border: share of those on a board's border.
        border_share: share of all corners on a board's border.
    """

    border_ratio: float
    radial_ratio: float
    rejected: int
    rejected_on_border: float
    border_share: float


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
    radius = np.hypot(*(np.asarray(image_points, dtype=np.float64) - principal_point).T)
    outer = radius > (2.0 / 3.0) * float(radius.max()) if len(radius) else radius > 0
    flagged = np.asarray(outlier, dtype=bool)
    n_out = int(flagged.sum())
    return Structure(
        _ratio(sq, border),
        _ratio(sq, outer),
        n_out,
        float(np.mean(border[flagged])) if n_out else math.nan,
        float(np.mean(border)) if len(border) else math.nan,
    )
