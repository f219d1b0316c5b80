"""The quality gate: a verdict (pass / warn / fail) with named reasons for every fit.

A fit that is plainly wrong must be refused, not served: the wrong board size
gives RMS 5 px and a skew of half the focal length, three copies of one image
give any focal length, boards that are all nearly parallel to the image do not
determine it. :func:`assess` measures a :class:`~calib.calibration.results.CalibrationResult`
against a :class:`QualityPolicy` of named thresholds and returns a
:class:`Verdict`: ``fail`` when any check fails, else ``warn`` when any warns,
else ``pass``; each :class:`Reason` carries the measured value and the
threshold it crossed.

The checks (``Reason.check``):

* ``rms`` -- RMS over the inliers, px;
* ``view_rms`` -- the worst view's inlier RMS over the median view's;
* ``converged`` -- the optimiser reached its tolerance;
* ``usable`` -- r f(r) increases over the fit's own points (it does not fold);
* ``monotonic_corners`` -- r f(r) increases out to the image corners;
* ``focal`` -- alpha and beta in image diagonals;
* ``skew`` -- |gamma| / alpha;
* ``aspect`` -- beta / alpha;
* ``principal_point`` -- distance of (u0, v0) from the image centre, in image
  widths / heights;
* ``duplicate_images`` / ``duplicate_views`` -- views of one image (same hash)
  or with (nearly) the same corners;
* ``distinct_poses`` -- views left once duplicates count once;
* ``tilt`` -- the largest angle between a board and the image plane: boards
  parallel to the image do not fix the focal length;
* ``orientation_spread`` -- the largest angle between two boards: parallel
  boards are Zhang's degenerate case;
* ``coverage`` -- share of the cells of a grid over the image holding corners;
* ``field_coverage`` -- for a wide lens (image corners at least ``wide_field_deg``
  off the axis), the largest angle from the axis the kept corners reach over the
  image corners' angle: beyond the corners the lens is extrapolated, and the field
  a profile is trusted over is the field its corners covered;
* ``outliers`` -- share of corners the robust refinement rejected;
* ``border_structure`` / ``radial_structure`` -- RMS of the boards' border corners
  over the inner ones, of the outer third of the image radius over the rest (all
  corners, :mod:`calib.calibration.structure`);
* ``row_column_structure`` -- the largest mean residual of one board row or column
  of one view over the RMS of the other corners: a line of corners displaced
  together (a bent or misprinted board, a detector slipping along an edge);
* ``systematic_rejection`` -- most rejected corners on the boards' border: the rule
  removed what the model or the detector cannot follow, not detection errors;
* ``conditioning`` -- the largest variance inflation of a parameter in J^T J;
* ``focal_std`` -- the standard deviation of alpha relative to alpha.

The defaults are set from the real data sets (OpenCV's left/right boards and
Zhang's data pass with a margin of 2-10x on every check, see
docs/conventions.md) and from what no working camera does.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from calib.calibration.plausible import corner_angle
from calib.calibration.structure import measure as measure_structure
from calib.calibration.verdict import FAIL, WARN, Reason, Verdict
from calib.errors import InvalidParameterError
from calib.jsonsafe import finite_or_none
from calib.projections import ANGULAR
from calib.projections.angular import angles_of_rays

if TYPE_CHECKING:
    from calib.calibration.results import CalibrationResult


@dataclass(frozen=True)
class QualityPolicy:
    """The named thresholds of the gate (``warn_*`` warn, ``fail_*`` fail).

    Attributes:
        warn_rms_px, fail_rms_px: inlier RMS, px.
        warn_view_rms_ratio, fail_view_rms_ratio: worst view's RMS / median view's.
        view_rms_floor_px: views with an RMS below this are never named by ``view_rms``.
        min_focal_diagonals, max_focal_diagonals: focal lengths in image diagonals
            (0.1: a 160 deg fisheye; 20: a ~3 deg telephoto).
        warn_skew_ratio, fail_skew_ratio: |gamma| / alpha.
        warn_aspect_ratio, fail_aspect_ratio: beta / alpha (or its inverse) above this.
        warn_principal_offset, fail_principal_offset: |u0 - cx| / w or |v0 - cy| / h.
        duplicate_px: views whose corners are within this median distance are one pose.
        min_distinct_poses: fewer distinct poses fail.
        warn_min_tilt_deg, fail_min_tilt_deg: the most tilted board, deg.
        warn_min_spread_deg, fail_min_spread_deg: the largest angle between two boards.
        coverage_grid: cells per side of the coverage grid.
        warn_min_coverage, fail_min_coverage: share of cells holding corners.
        wide_field_deg: a lens whose image corners are at least this far off the axis
            (degrees, half the diagonal field) is wide: ``field_coverage`` judges it.
        warn_min_field_reach: the kept corners' largest angle from the axis over the
            image corners' angle, below which the outer field counts as not covered.
        warn_outlier_share: share of corners rejected as outliers.
        warn_border_rms_ratio: RMS of border corners / inner corners.
        warn_radial_rms_ratio: RMS of the outer third of the radius / the rest.
        warn_line_offset_ratio: the largest mean residual of a board row or column
            (per view, at least 5 corners) / the RMS of the other corners.
        systematic_border_share: rejection is systematic when at least this share
            of the rejected corners (and at least ``systematic_min_rejected``) lie on
            the boards' border, while the border holds at most
            ``systematic_max_border_share`` of all corners.
        fail_systematic_share: systematic rejection of more than this share of all
            corners fails.
        warn_inflation, fail_inflation: largest variance inflation 1 / (1 - R^2).
        warn_focal_std_ratio, fail_focal_std_ratio: std(alpha) / alpha.
    """

    warn_rms_px: float = 1.0
    fail_rms_px: float = 2.0
    warn_view_rms_ratio: float = 3.0
    fail_view_rms_ratio: float = 5.0
    view_rms_floor_px: float = 0.3
    min_focal_diagonals: float = 0.1
    max_focal_diagonals: float = 20.0
    warn_skew_ratio: float = 0.01
    fail_skew_ratio: float = 0.05
    warn_aspect_ratio: float = 1.05
    fail_aspect_ratio: float = 1.25
    warn_principal_offset: float = 0.15
    fail_principal_offset: float = 0.3
    duplicate_px: float = 1.0
    min_distinct_poses: int = 3
    warn_min_tilt_deg: float = 15.0
    fail_min_tilt_deg: float = 8.0
    warn_min_spread_deg: float = 10.0
    fail_min_spread_deg: float = 5.0
    coverage_grid: int = 8
    warn_min_coverage: float = 0.35
    fail_min_coverage: float = 0.1
    wide_field_deg: float = 50.0
    warn_min_field_reach: float = 0.85
    warn_outlier_share: float = 0.04
    warn_border_rms_ratio: float = 2.0
    warn_radial_rms_ratio: float = 2.0
    warn_line_offset_ratio: float = 3.0
    systematic_border_share: float = 0.8
    systematic_min_rejected: int = 5
    systematic_max_border_share: float = 0.7
    fail_systematic_share: float = 0.04
    warn_inflation: float = 1e6
    fail_inflation: float = 1e9
    warn_focal_std_ratio: float = 0.01
    fail_focal_std_ratio: float = 0.05

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InvalidParameterError(f"quality {f.name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value >= 0):
                raise InvalidParameterError(
                    f"quality {f.name} must be finite and >= 0, got {value}"
                )
        if self.coverage_grid < 1 or int(self.coverage_grid) != self.coverage_grid:
            raise InvalidParameterError(
                f"quality coverage_grid must be a positive integer, got {self.coverage_grid}"
            )

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def with_overrides(self, values: Mapping[str, Any]) -> QualityPolicy:
        """A copy with ``values`` (name -> number) replaced.

        Raises:
            InvalidParameterError: an unknown name (the known ones listed) or a bad value.
        """
        unknown = sorted(set(values) - set(self.names()))
        if unknown:
            raise InvalidParameterError(
                f"unknown quality threshold(s) {unknown}; known: {', '.join(self.names())}"
            )
        converted: dict[str, Any] = {}
        for name, value in values.items():
            kind = type(getattr(self, name))
            try:
                converted[name] = kind(value)
            except (TypeError, ValueError) as exc:
                raise InvalidParameterError(
                    f"quality {name} must be a number, got {value!r}"
                ) from exc
        return replace(self, **converted)


class _Findings:
    def __init__(self) -> None:
        self.reasons: list[Reason] = []

    def add(self, check: str, level: str, value: float, threshold: float, message: str) -> None:
        self.reasons.append(
            Reason(check, level, finite_or_none(value), finite_or_none(threshold), message)
        )

    def above(self, check: str, value: float, warn: float, fail: float, what: str) -> None:
        """A finding when ``value`` exceeds ``warn`` (or ``fail``); NaN fails."""
        if not math.isfinite(value) or value > fail:
            self.add(check, FAIL, value, fail, f"{what} {value:.4g} > {fail:.4g}")
        elif value > warn:
            self.add(check, WARN, value, warn, f"{what} {value:.4g} > {warn:.4g}")

    def below(self, check: str, value: float, warn: float, fail: float, what: str) -> None:
        if not math.isfinite(value) or value < fail:
            self.add(check, FAIL, value, fail, f"{what} {value:.4g} < {fail:.4g}")
        elif value < warn:
            self.add(check, WARN, value, warn, f"{what} {value:.4g} < {warn:.4g}")


def assess(result: CalibrationResult, policy: QualityPolicy | None = None) -> Verdict:
    """The verdict of the gate on one fit (see the module docstring for the checks).

    Example:
        >>> from calib.calibration.calibrate import calibrate
        >>> from calib.simulate import virtual_camera
        >>> cam = virtual_camera(1)
        >>> fit = calibrate(cam.views(0.2), cam.image_size, "r2r4")
        >>> assess(fit).status in ("pass", "warn")
        True
    """
    p = policy or QualityPolicy()
    out = _Findings()
    _fit_checks(result, p, out)
    _camera_checks(result, p, out)
    _pose_checks(result, p, out)
    return Verdict.of(out.reasons)


def _fit_checks(res: CalibrationResult, p: QualityPolicy, out: _Findings) -> None:
    out.above("rms", res.rms, p.warn_rms_px, p.fail_rms_px, "inlier RMS (px)")
    rms = np.array([v.rms for v in res.views], dtype=np.float64)
    finite = rms[np.isfinite(rms)]
    if len(finite) and float(finite.max()) > p.view_rms_floor_px:
        worst = int(np.nanargmax(rms))
        ratio = float(finite.max() / np.median(finite))
        out.above(
            "view_rms",
            ratio,
            p.warn_view_rms_ratio,
            p.fail_view_rms_ratio,
            f"view {res.views[worst].name!r}: RMS / median view RMS",
        )
    if not res.convergence.success:
        out.add(
            "converged",
            FAIL,
            float(res.convergence.nfev),
            math.nan,
            f"the refinement did not converge ({res.convergence.message}; "
            f"{res.convergence.nfev} evaluations)",
        )
    if not res.usable:
        out.add("usable", FAIL, res.r_points, math.nan, res.unusable_reason or "folds")
    if not res.monotonic and res.model.projection == ANGULAR:
        theta = corner_angle(res.intrinsics, res.model, res.image_size)
        out.add(
            "monotonic_corners",
            WARN,
            math.degrees(res.model.valid_angle()),
            math.degrees(theta),
            f"theta h(theta) stops increasing at {math.degrees(res.model.valid_angle()):.2f} "
            "deg from the axis, before the image corners"
            + (f" ({math.degrees(theta):.2f} deg)" if math.isfinite(theta) else "")
            + ": maps are masked beyond it",
        )
    elif not res.monotonic:
        out.add(
            "monotonic_corners",
            WARN,
            res.valid_radius,
            res.r_corners,
            f"r f(r) stops increasing at r = {res.valid_radius:.4g}, before the image "
            "corners"
            + (f" (r = {res.r_corners:.4g})" if math.isfinite(res.r_corners) else "")
            + ": maps are masked beyond it",
        )
    share = res.n_outliers / max(len(res.residuals), 1)
    if share > p.warn_outlier_share:
        out.add(
            "outliers",
            WARN,
            share,
            p.warn_outlier_share,
            f"{res.n_outliers} corners ({100 * share:.1f} %) rejected as outliers "
            f"> {100 * p.warn_outlier_share:.1f} %",
        )
    _structure_checks(res, p, out)
    out.above(
        "conditioning",
        res.variance_inflation,
        p.warn_inflation,
        p.fail_inflation,
        "largest variance inflation of a parameter",
    )
    std = res.std.get("alpha", math.nan)
    out.above(
        "focal_std",
        std / res.intrinsics.alpha,
        p.warn_focal_std_ratio,
        p.fail_focal_std_ratio,
        "std(alpha) / alpha",
    )


def _camera_checks(res: CalibrationResult, p: QualityPolicy, out: _Findings) -> None:
    k = res.intrinsics
    w, h = res.image_size
    diagonal = math.hypot(w, h)
    for name, f in (("alpha", k.alpha), ("beta", k.beta)):
        ratio = f / diagonal
        if not (p.min_focal_diagonals <= ratio <= p.max_focal_diagonals):
            bound = (
                p.min_focal_diagonals if ratio < p.min_focal_diagonals else p.max_focal_diagonals
            )
            out.add(
                "focal",
                FAIL,
                ratio,
                bound,
                f"{name} = {f:.4g} px is {ratio:.3g} image diagonals, outside "
                f"[{p.min_focal_diagonals:g}, {p.max_focal_diagonals:g}]",
            )
    out.above(
        "skew", abs(k.gamma) / k.alpha, p.warn_skew_ratio, p.fail_skew_ratio, "|gamma| / alpha"
    )
    aspect = k.beta / k.alpha
    out.above(
        "aspect",
        max(aspect, 1.0 / aspect),
        p.warn_aspect_ratio,
        p.fail_aspect_ratio,
        f"beta / alpha = {aspect:.4g}: its distance from 1, as a ratio,",
    )
    offset = max(abs(k.u0 - (w - 1) / 2) / w, abs(k.v0 - (h - 1) / 2) / h)
    out.above(
        "principal_point",
        offset,
        p.warn_principal_offset,
        p.fail_principal_offset,
        f"principal point ({k.u0:.1f}, {k.v0:.1f}) off the image centre by (image sides)",
    )


def _pose_checks(res: CalibrationResult, p: QualityPolicy, out: _Findings) -> None:
    groups = _pose_groups(res, p.duplicate_px, out)
    distinct = len(set(groups))
    if distinct < p.min_distinct_poses:
        out.add(
            "distinct_poses",
            FAIL,
            distinct,
            p.min_distinct_poses,
            f"{distinct} distinct board pose(s) among {len(res.views)} views < "
            f"{p.min_distinct_poses}: the intrinsics are not determined",
        )
    normals = np.array([cv2.Rodrigues(v.rvec)[0][:, 2] for v in res.views])
    tilts = np.degrees(np.arccos(np.clip(np.abs(normals[:, 2]), 0.0, 1.0)))
    out.below(
        "tilt",
        float(tilts.max()),
        p.warn_min_tilt_deg,
        p.fail_min_tilt_deg,
        "largest board tilt against the image plane (deg)",
    )
    cos = np.clip(np.abs(normals @ normals.T), 0.0, 1.0)
    spread = float(np.degrees(np.arccos(cos.min())))
    out.below(
        "orientation_spread",
        spread,
        p.warn_min_spread_deg,
        p.fail_min_spread_deg,
        "largest angle between two boards (deg)",
    )
    if res.image_points is not None:
        out.below(
            "coverage",
            _coverage(res.image_points, res.image_size, int(p.coverage_grid)),
            p.warn_min_coverage,
            p.fail_min_coverage,
            f"share of the {int(p.coverage_grid)}x{int(p.coverage_grid)} image cells "
            "holding corners",
        )
        _field_check(res, p, out)


def _field_check(res: CalibrationResult, p: QualityPolicy, out: _Findings) -> None:
    """``field_coverage``: how far toward the image corners a wide lens's corners reach."""
    if res.image_points is None:
        return
    image = corner_angle(res.intrinsics, res.model, res.image_size)
    if not (math.isfinite(image) and image >= math.radians(p.wide_field_deg)):
        return  # not a wide lens (or no ray at the corners: monotonic_corners says so)
    kept = res.image_points if res.outlier is None else res.image_points[~res.outlier]
    rays, ok = res.model.undistort_rays(res.intrinsics.normalized_from_pixels(kept))
    theta, _ = angles_of_rays(rays[ok])
    reach = float(theta.max()) if len(theta) else 0.0
    ratio = reach / image
    if ratio < p.warn_min_field_reach:
        out.add(
            "field_coverage",
            WARN,
            ratio,
            p.warn_min_field_reach,
            f"the corners reach {math.degrees(reach):.1f} deg from the axis, "
            f"{ratio:.2f} of the image corners' {math.degrees(image):.1f} deg "
            f"< {p.warn_min_field_reach:g}: the outer field is extrapolated, not covered",
        )


def _pose_groups(res: CalibrationResult, duplicate_px: float, out: _Findings) -> list[int]:
    """The index of the first view each view duplicates (itself when none), and warnings.

    One warning per kind: same image hash, or the same corners within ``duplicate_px``.
    """
    distances = _corner_distances(res)
    groups = list(range(len(res.views)))
    same_image: list[str] = []
    same_corners: list[str] = []
    closest = math.inf
    for j, vj in enumerate(res.views):
        for i in range(j):
            if groups[i] != i:
                continue
            vi = res.views[i]
            if vi.sha256 is not None and vi.sha256 == vj.sha256:
                groups[j] = i
                same_image.append(f"{vj.name!r} = {vi.name!r}")
                break
            distance = float(distances[i, j])
            if distance < duplicate_px:
                groups[j] = i
                same_corners.append(f"{vj.name!r} ~ {vi.name!r}")
                closest = min(closest, distance)
                break
    if same_image:
        out.add(
            "duplicate_images",
            WARN,
            len(same_image),
            0,
            f"{len(same_image)} view(s) are copies of another image (same sha256): "
            + _listing(same_image),
        )
    if same_corners:
        out.add(
            "duplicate_views",
            WARN,
            closest,
            duplicate_px,
            f"{len(same_corners)} view(s) have the corners of another view (median distance "
            f"down to {closest:.3g} px < {duplicate_px:g} px): " + _listing(same_corners),
        )
    return groups


def _listing(items: list[str], most: int = 5) -> str:
    return ", ".join(items[:most]) + (f" and {len(items) - most} more" if len(items) > most else "")


#: Corner distances computed at once by :func:`_corner_distances` at most.
DISTANCE_CHUNK = 1 << 20


def _corner_distances(res: CalibrationResult) -> Any:
    """``(V, V)`` median distance between the corners of views i and j.

    A distance is taken when the two views see the same target points in the same
    order (else infinity; infinity on the diagonal): one median over many pairs at
    a time.
    """
    n_views = len(res.views)
    out = np.full((n_views, n_views), math.inf)
    if res.image_points is None or res.object_points is None:
        return out
    starts = res.view_starts
    same: dict[bytes, list[int]] = {}  # views with identical target points
    for i in range(n_views):
        obj = np.ascontiguousarray(res.object_points[starts[i] : starts[i + 1]]) + 0.0  # -0 = 0
        same.setdefault(obj.tobytes() + obj.shape[0].to_bytes(8, "little"), []).append(i)
    for members in same.values():
        if len(members) < 2:
            continue
        points = np.stack([res.image_points[starts[i] : starts[i + 1]] for i in members])
        index = np.asarray(members)
        rows = max(1, DISTANCE_CHUNK // (len(members) * points.shape[1]))
        for k in range(0, len(members), rows):
            d = points[k : k + rows, None] - points[None]  # (rows, members, n, 2)
            out[np.ix_(index[k : k + rows], index)] = np.median(
                np.hypot(d[..., 0], d[..., 1]), axis=-1
            )
    np.fill_diagonal(out, math.inf)
    return out


def _coverage(points: Any, image_size: tuple[int, int], grid: int) -> float:
    w, h = image_size
    ix = np.clip(((points[:, 0] + 0.5) / w * grid).astype(int), 0, grid - 1)
    iy = np.clip(((points[:, 1] + 0.5) / h * grid).astype(int), 0, grid - 1)
    cells = np.zeros((grid, grid), dtype=bool)
    cells[iy, ix] = True
    return float(cells.mean())


def _structure_checks(res: CalibrationResult, p: QualityPolicy, out: _Findings) -> None:
    """Residual structure (:mod:`calib.calibration.structure`) and systematic rejection."""
    obj, img, flags = res.object_points, res.image_points, res.outlier
    if obj is None or img is None or flags is None or not len(res.residuals):
        return  # a result read without its per-point arrays
    if len(obj) != len(res.residuals):
        return
    s = measure_structure(
        res.residuals,
        img,
        obj,
        res.view_starts,
        flags,
        (res.intrinsics.u0, res.intrinsics.v0),
    )
    if s.border_ratio > p.warn_border_rms_ratio:
        out.add(
            "border_structure",
            WARN,
            s.border_ratio,
            p.warn_border_rms_ratio,
            f"corners on the boards' border have {s.border_ratio:.2f}x the RMS of the inner "
            "ones (over all corners): the detector at the board's edge or a bent board",
        )
    if s.radial_ratio > p.warn_radial_rms_ratio:
        out.add(
            "radial_structure",
            WARN,
            s.radial_ratio,
            p.warn_radial_rms_ratio,
            f"corners in the outer third of the image radius have {s.radial_ratio:.2f}x the "
            "RMS of the rest: the lens model does not follow the periphery",
        )
    if s.line_ratio > p.warn_line_offset_ratio:
        out.add(
            "row_column_structure",
            WARN,
            s.line_ratio,
            p.warn_line_offset_ratio,
            f"the corners of {s.line} are displaced together by {s.line_ratio:.2f}x the RMS "
            "of the other corners (their mean residual, over all corners): a bent or "
            "misprinted board or a detector slipping along one line",
        )
    if (
        s.rejected >= p.systematic_min_rejected
        and s.rejected_on_border >= p.systematic_border_share
        and s.border_share <= p.systematic_max_border_share
    ):
        share = s.rejected / len(res.residuals)
        level = FAIL if share > p.fail_systematic_share else WARN
        out.add(
            "systematic_rejection",
            level,
            s.rejected_on_border,
            p.systematic_border_share,
            f"{100 * s.rejected_on_border:.0f} % of the {s.rejected} rejected corners lie on "
            f"the boards' border, which holds {100 * s.border_share:.0f} % of the corners: "
            f"rejection is systematic ({100 * share:.1f} % of all corners; RMS over all "
            f"corners {res.rms_all:.3g} px)",
        )
