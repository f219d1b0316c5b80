"""The outlier rule of the robust refinement: which corners a fit may set aside.

A corner is set aside when its *detection* is wrong, not when the model cannot
reach it. A model error (a lens the model cannot follow, the board's periphery)
moves neighbouring corners alike; a wrong detection moves one corner against its
neighbours. So each corner is judged by its **local residual**
(:func:`local_residuals`): its residual minus the median of its board neighbours'
residuals (the corners within :data:`NEIGHBOUR_RADIUS` board spacings, itself
left out; the median, so that one wrong corner does not move its neighbours'
reference). Then, after a fit, a
corner is an outlier when its local residual's length exceeds ``k sigma``,
sigma being a robust (MAD-based) estimate of the noise per image coordinate,
so a few gross errors do not inflate it:

    sigma = 1.4826 * median(| r - median(r) |)     (both coordinates pooled)

**Each kind of corner against its own kind** (:func:`outlier_scales`): the
detector is worse at a board's outer rows and columns (the sub-pixel window
reaches the board's margin; docs/trust.md measures it), so sigma is taken over
the local residuals of the border corners (pooled over the views) for a border
corner, and over the inner ones for an inner corner; the border's never below
the inner's (a border corner is never judged more strictly than an inner one).
With fewer than :data:`MIN_GROUP_CORNERS` corners in either group, one sigma
over all local residuals serves both. Measured (MAD sigma of the local
residuals, border / inner): 1.38 on OpenCV's left boards, 1.20 on the right,
0.86 on Zhang's data, 0.95-1.02 on the simulator.

For Gaussian noise of that sigma the residual length is Rayleigh distributed and
``P(|r| > k sigma) = exp(-k^2 / 2)``: :data:`OUTLIER_K` = 5 flags 4e-6 of good
corners with Gaussian noise; real corner residuals have heavier tails (on
OpenCV's left and right boards k = 5 rejects 3 %, k = 4 4-5 %, k = 6 2 %).
A residual below :data:`MIN_OUTLIER_PX` is never an outlier. At most
:data:`MAX_OUTLIER_SHARE` of all points (the farthest out in their own scale first) and never more than half of one view's points are flagged: a
fit that needs more is not rescued by rejection, and the quality gate says so.
docs/conventions.md explains the choice against a robust loss.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.calibration.structure import border_mask
from calib.camera import FloatArray
from calib.errors import InvalidParameterError

#: Residual threshold in robust sigmas.
OUTLIER_K = 5.0
#: A residual below this is never an outlier, px: it is at the accuracy of the corner
#: detectors themselves (and keeps noise-free data from losing points to rounding).
MIN_OUTLIER_PX = 0.1
#: Largest share of all points that may be rejected.
MAX_OUTLIER_SHARE = 0.05
#: Largest share of one view's points that may be rejected.
MAX_VIEW_SHARE = 0.5
#: Fit / reject / refit rounds at most (the set usually settles in two).
MAX_ROUNDS = 5
#: MAD of a Gaussian is 0.6745 sigma.
MAD_TO_SIGMA = 1.4826
#: Board neighbours of a corner: those within this many board spacings (a 5 x 5 block).
NEIGHBOUR_RADIUS = 2.9
#: Fewer neighbours than this: the corner is judged by its plain residual.
MIN_NEIGHBOURS = 4
#: Fewer border (or inner) corners than this: one noise scale for all corners.
MIN_GROUP_CORNERS = 30


@dataclass(frozen=True)
class OutlierPolicy:
    """The named settings of outlier rejection (defaults as documented above)."""

    k: float = OUTLIER_K
    min_residual_px: float = MIN_OUTLIER_PX
    max_share: float = MAX_OUTLIER_SHARE
    max_view_share: float = MAX_VIEW_SHARE
    max_rounds: int = MAX_ROUNDS

    def __post_init__(self) -> None:
        if not (self.k > 0 and np.isfinite(self.k)):
            raise InvalidParameterError(f"outlier threshold k must be > 0, got {self.k!r}")
        if not (0 <= self.max_share < 0.5 and 0 <= self.max_view_share < 1):
            raise InvalidParameterError(
                f"outlier shares must be in [0, 0.5) and [0, 1), got {self.max_share!r} "
                f"and {self.max_view_share!r}"
            )
        if self.max_rounds < 1:
            raise InvalidParameterError(f"max_rounds must be >= 1, got {self.max_rounds!r}")


def robust_sigma(residuals: FloatArray) -> float:
    """The MAD estimate of the noise per coordinate of ``(N, 2)`` residuals, px."""
    r = np.asarray(residuals, dtype=np.float64).reshape(-1)
    return float(MAD_TO_SIGMA * np.median(np.abs(r - np.median(r))))


def local_residuals(
    residuals: FloatArray, object_points: FloatArray, starts: NDArray[np.int64]
) -> FloatArray:
    """``(N, 2)`` each corner's residual minus the median of its board neighbours'.

    Per view, the neighbours of a corner are the other corners within
    :data:`NEIGHBOUR_RADIUS` times the board spacing (the median distance between
    nearest corners on the board); the median is per coordinate. A corner with
    fewer than :data:`MIN_NEIGHBOURS` neighbours keeps its plain residual.
    """
    res = np.asarray(residuals, dtype=np.float64)
    obj = np.asarray(object_points, dtype=np.float64)[:, :2]
    out = res.copy()
    for a, b in itertools.pairwise(starts):
        X = obj[a:b]
        if len(X) < MIN_NEIGHBOURS + 1:
            continue
        d = np.linalg.norm(X[:, None, :] - X[None, :, :], axis=-1)
        np.fill_diagonal(d, np.inf)
        spacing = float(np.median(d.min(axis=1)))
        if not spacing > 0:
            continue
        near = d <= NEIGHBOUR_RADIUS * spacing
        for i in np.flatnonzero(near.sum(axis=1) >= MIN_NEIGHBOURS):
            out[a + i] = res[a + i] - np.median(res[a + np.flatnonzero(near[i])], axis=0)
    return out


def outlier_scales(local: FloatArray, border: NDArray[np.bool_]) -> tuple[float, float]:
    """The noise scales ``(inner, border)`` the corners are judged by, px per coordinate.

    Each is :func:`robust_sigma` of its group's ``(N, 2)`` local residuals, the
    border's at least the inner's; with fewer than :data:`MIN_GROUP_CORNERS`
    corners in a group both are that of all corners.
    """
    local = np.asarray(local, dtype=np.float64)
    border = np.asarray(border, dtype=bool)
    n_border = int(border.sum())
    if min(n_border, len(border) - n_border) < MIN_GROUP_CORNERS:
        sigma = robust_sigma(local)
        return sigma, sigma
    inner = robust_sigma(local[~border])
    return inner, max(robust_sigma(local[border]), inner)


def flag_outliers(
    residuals: FloatArray,
    starts: NDArray[np.int64],
    policy: OutlierPolicy | None = None,
    min_points_per_view: int = 4,
    object_points: FloatArray | None = None,
) -> NDArray[np.bool_]:
    """``(N,)`` True for points whose (local) residual exceeds ``k`` robust sigmas.

    Args:
        residuals: ``(N, 2)`` observed minus predicted pixels of every point.
        starts: ``(V + 1,)`` offsets of each view's points.
        policy: the thresholds (default :class:`OutlierPolicy`).
        min_points_per_view: points a view keeps whatever its residuals.
        object_points: ``(N, 3)`` the corners on the board; given, each corner is
            judged by its :func:`local_residuals` against the scale of its kind
            (border or inner, :func:`outlier_scales`: the documented rule), else by
            its plain residual against one scale.

    Returns:
        The outlier flags; within the bounds the farthest out (in its own
        scale) go first.
    """
    policy = policy or OutlierPolicy()
    if object_points is None:
        sigma = np.full(len(residuals), robust_sigma(residuals))
    else:
        residuals = local_residuals(residuals, object_points, starts)
        border = border_mask(object_points, starts)
        inner_sigma, border_sigma = outlier_scales(residuals, border)
        sigma = np.where(border, border_sigma, inner_sigma)
    norms = np.hypot(residuals[:, 0], residuals[:, 1])
    flagged = np.zeros(len(norms), dtype=bool)
    excess = norms / np.maximum(sigma, 1e-300)
    candidates = np.flatnonzero(norms > np.maximum(policy.k * sigma, policy.min_residual_px))
    budget = int(policy.max_share * len(norms))
    view_of = np.searchsorted(starts, np.arange(len(norms)), side="right") - 1
    counts = np.diff(starts)
    left = np.minimum(
        np.floor(policy.max_view_share * counts), np.maximum(counts - min_points_per_view, 0)
    ).astype(np.int64)
    for i in candidates[np.argsort(-excess[candidates])]:
        if budget <= 0:
            break
        v = view_of[i]
        if left[v] <= 0:
            continue
        flagged[i] = True
        left[v] -= 1
        budget -= 1
    return flagged
