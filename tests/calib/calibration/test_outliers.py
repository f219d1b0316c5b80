"""Tests of the robust refinement (calib.calibration.outliers and its loop in calib.calibration.calibrate)."""

from __future__ import annotations

import numpy as np
import pytest

from calib.calibration import CalibrationResult, calibrate
from calib.calibration.outliers import (
    OutlierPolicy,
    flag_outliers,
    local_residuals,
    outlier_scales,
    robust_sigma,
)
from calib.calibration.structure import border_mask
from calib.errors import InvalidParameterError
from calib.models import make_model
from calib.profiles.profile import INTRINSIC_NAMES
from calib.simulate import chessboard_camera
from calib.targets import View
from tests.support.refinement import sparse_jacobian

NOISE_PX = 0.2


def _moved(
    views: list[View], share: float, rng: np.random.Generator
) -> tuple[list[View], set[int]]:
    """The views with ``share`` of all corners moved by 4-25 px in a random direction,
    and the indices (into the concatenated points) of the moved ones."""
    counts = [len(v.image_points) for v in views]
    total = sum(counts)
    chosen = set(rng.choice(total, size=round(share * total), replace=False).tolist())
    out, start = [], 0
    for v, n in zip(views, counts, strict=True):
        pts = v.image_points.copy()
        for i in range(n):
            if start + i in chosen:
                angle = rng.uniform(0, 2 * np.pi)
                pts[i] += rng.uniform(4.0, 25.0) * np.array([np.cos(angle), np.sin(angle)])
        out.append(View(v.name, v.object_points, pts))
        start += n
    return out, chosen


def test_moved_corners_are_flagged_and_the_fit_stays_within_one_sigma() -> None:
    # 20 views of a 9x6 board (1080 corners), 0.2 px noise, 2 % of corners moved by
    # 4-25 px. Reference: the robust fit of the same noisy data without the moves.
    truth = make_model("r2r4", {"k1": -0.25, "k2": 0.08})
    cam = chessboard_camera(truth, views=20)
    rng = np.random.default_rng(11)
    clean = cam.views(NOISE_PX, rng)
    dirty, moved = _moved(clean, 0.02, rng)
    ref = calibrate(clean, cam.image_size, "piecewise")
    fit = calibrate(dirty, cam.image_size, "piecewise")
    assert isinstance(ref, CalibrationResult) and isinstance(fit, CalibrationResult)
    flagged = set(np.flatnonzero(fit.outlier_mask).tolist())
    good = len(fit.residuals) - len(moved)
    assert len(flagged & moved) >= 0.95 * len(moved)
    assert len(flagged - moved) <= 0.005 * good
    for name in ("alpha", "beta", "u0", "v0", "gamma"):
        assert abs(getattr(fit.intrinsics, name) - getattr(ref.intrinsics, name)) < ref.std[name]
    for name, value in ref.model.params.items():
        assert abs(fit.model.params[name] - value) < ref.std[name], name
    # The listing names each flagged corner by view and index into that view.
    assert len(fit.outliers) == fit.n_outliers
    names = [v.name for v in fit.views]
    listed = {int(fit.view_starts[names.index(o["view"])]) + o["index"] for o in fit.outliers}
    assert listed == flagged
    assert min(o["residual"] for o in fit.outliers) > 4 * NOISE_PX
    # Without rejection the moved corners pull the fit far off.
    plain = calibrate(dirty, cam.image_size, "piecewise", outlier_rejection=False)
    assert isinstance(plain, CalibrationResult)
    assert plain.n_outliers == 0 and plain.rms == plain.rms_all
    assert abs(plain.intrinsics.alpha - ref.intrinsics.alpha) > 3 * ref.std["alpha"]


def test_gaussian_noise_loses_no_corner() -> None:
    truth = make_model("r2r4", {"k1": -0.25, "k2": 0.08})
    cam = chessboard_camera(truth, views=10)
    fit = calibrate(cam.views(NOISE_PX, np.random.default_rng(3)), cam.image_size, "r2r4")
    assert isinstance(fit, CalibrationResult)
    assert fit.n_outliers == 0
    assert fit.sigma == pytest.approx(NOISE_PX, rel=0.1)


def test_share_bounds_hold() -> None:
    rng = np.random.default_rng(0)
    residuals = rng.normal(0, 0.2, (400, 2))
    residuals[:60] += 10.0  # 15 % gross errors, 40 in the first view
    starts = np.array([0, 40, 400])
    policy = OutlierPolicy(max_share=0.05, max_view_share=0.5)
    flagged = flag_outliers(residuals, starts, policy)
    assert flagged.sum() == 20  # 5 % of 400
    assert flagged[:40].sum() <= 20
    assert robust_sigma(residuals) < 0.4  # the MAD ignores the 15 % gross errors
    with pytest.raises(InvalidParameterError):
        OutlierPolicy(k=0.0)
    with pytest.raises(InvalidParameterError):
        OutlierPolicy(max_share=0.6)


def _grid_board(views: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``views`` 9 x 6 boards of unit squares: object points, view starts, border flags."""
    one = np.array([[x, y, 0.0] for y in range(6) for x in range(9)])
    obj = np.concatenate([one] * views)
    starts = np.arange(views + 1) * len(one)
    return obj, starts, border_mask(obj, starts)


def test_border_corners_are_judged_against_the_border() -> None:
    # Residuals as the detector leaves them on real boards: noisier on the border (3x here).
    # The border's own scale, not the pooled one, decides; a 3 px error there is still
    # caught. Reference: the drawn noise (5 sigma of a Rayleigh law flags 4e-6 of the
    # corners: none of these 520 border corners) and the pooled-scale count computed here.
    obj, starts, border = _grid_board(20)
    rng = np.random.default_rng(7)
    residuals = rng.normal(0.0, 1.0, (len(obj), 2)) * np.where(border, 0.3, 0.1)[:, None]
    local = local_residuals(residuals, obj, starts)
    inner_sigma, border_sigma = outlier_scales(local, border)
    assert border_sigma > 2.5 * inner_sigma
    pooled = np.hypot(*local.T) > 5 * robust_sigma(local)
    assert pooled[border].sum() >= 10  # one scale for all: the border would lose corners
    flagged = flag_outliers(residuals, starts, object_points=obj)
    assert not flagged.any()
    moved = residuals.copy()
    i = int(np.flatnonzero(border)[100])
    moved[i] += 3.0 / np.sqrt(2.0)
    assert np.flatnonzero(flag_outliers(moved, starts, object_points=obj)).tolist() == [i]
    # a border that is no worse is judged by the inner scale (never more strictly)
    calm = rng.normal(0.0, 1.0, (len(obj), 2)) * np.where(border, 0.05, 0.1)[:, None]
    inner_sigma, border_sigma = outlier_scales(local_residuals(calm, obj, starts), border)
    assert border_sigma == inner_sigma
    # too few corners of one kind (a 3 x 3 board has one inner corner): one scale
    few = np.concatenate([np.array([[x, y, 0.0] for y in range(3) for x in range(3)])] * 5)
    few_starts = np.arange(6) * 9
    few_border = border_mask(few, few_starts)
    noise = rng.normal(0.0, 0.2, (len(few), 2))
    assert outlier_scales(noise, few_border) == (robust_sigma(noise),) * 2


def test_a_gross_error_on_the_border_is_caught_on_the_simulator() -> None:
    # A border corner moved by 3 px (15 sigma of the 0.2 px noise) is the only one set aside.
    truth = make_model("r2r4", {"k1": -0.25, "k2": 0.08})
    cam = chessboard_camera(truth, views=10)
    views = cam.views(NOISE_PX, np.random.default_rng(3))
    pts = views[2].image_points.copy()
    pts[4] += (3.0 / np.sqrt(2.0), -3.0 / np.sqrt(2.0))  # the middle of the first row
    views[2] = View(views[2].name, views[2].object_points, pts)
    fit = calibrate(views, cam.image_size, "r2r4")
    assert isinstance(fit, CalibrationResult)
    assert fit.outliers == [
        {"view": views[2].name, "index": 4, "residual": pytest.approx(3.0, abs=0.5)}
    ]


@pytest.mark.realdata
def test_real_boards_reject_a_small_share_and_lower_the_rms(opencv_views) -> None:
    # Measured on OpenCV's boards (docs/trust.md): border corners are judged against the
    # border's own noise scale (1.2-1.3x the inner's here), so fewer are set aside than
    # with one scale for all (24 and 25 corners); those still set aside lie on the board's
    # border (whole displaced lines among them), so the gate names the rejection
    # systematic. Reference: the border measured here independently.
    for views in opencv_views.values():
        fit = calibrate(views, (640, 480), "piecewise")
        assert isinstance(fit, CalibrationResult)
        share = fit.n_outliers / len(fit.residuals)
        assert 0 < share <= 0.05 and fit.n_outliers < 24
        assert fit.rms < fit.rms_all
        ids = np.concatenate([np.arange(len(v.object_points)) for v in views])
        border = (ids % 9 == 0) | (ids % 9 == 8) | (ids // 9 == 0) | (ids // 9 == 5)
        assert np.mean(border[fit.outlier_mask]) >= 0.8
        assert fit.object_points is not None
        local = local_residuals(fit.residuals, fit.object_points, fit.view_starts)
        inner_sigma, border_sigma = outlier_scales(local, border)
        assert 1.1 * inner_sigma < border_sigma < 1.5 * inner_sigma
        assert robust_sigma(local[border]) == border_sigma
        assert fit.verdict is not None and fit.verdict.status == "warn"
        reasons = {r.check: r for r in fit.verdict.reasons}
        assert reasons["systematic_rejection"].level == "warn"
        # one view's first board column is displaced as a whole (by about 1.1 px, measured:
        # 4.6x the other corners' RMS on both sides): the gate names it
        assert reasons["row_column_structure"].level == "warn"
        assert set(reasons) <= {"systematic_rejection", "border_structure", "row_column_structure"}


@pytest.mark.realdata
def test_a_gross_error_on_a_real_board_border_is_caught(opencv_views) -> None:
    # A border corner of OpenCV's left boards that the rule keeps, moved by 3 px (some 20x
    # the border's noise scale): it is set aside, and the rest of its row stays.
    views = list(opencv_views["left"])
    clean = calibrate(views, (640, 480), "piecewise")
    assert isinstance(clean, CalibrationResult)
    first = clean.outlier_mask[clean.view_starts[0] : clean.view_starts[1]]
    assert not first[:9].any()  # view 1's first board row: none set aside
    pts = views[0].image_points.copy()
    pts[4] += (3.0 / np.sqrt(2.0), 3.0 / np.sqrt(2.0))
    views[0] = View(views[0].name, views[0].object_points, pts)
    fit = calibrate(views, (640, 480), "piecewise")
    assert isinstance(fit, CalibrationResult)
    row = fit.outlier_mask[fit.view_starts[0] : fit.view_starts[0] + 9]
    assert np.flatnonzero(row).tolist() == [4]


@pytest.fixture(scope="module")
def opencv_views(shared_data) -> dict[str, list[View]]:
    from calib.targets import ChessboardTarget, load_image, views_from_detections

    board = ChessboardTarget((9, 6), 1.0)
    out = {}
    for side in ("left", "right"):
        paths = sorted((shared_data / "opencv-left").glob(f"{side}*.jpg"))
        detections = [board.detect(load_image(p), p.name) for p in paths]
        out[side] = views_from_detections(detections, board)[0]
    return out


@pytest.mark.realdata
def test_more_segments_never_end_worse_than_a_contained_space(opencv_views) -> None:
    # On the same corners (rejection off, so every fit sees the same points): the
    # space of K = 4 contains K = 2 and every K contains r1r2 (one quadratic).
    views = opencv_views["left"]
    fits = {
        key: calibrate(views, (640, 480), key, outlier_rejection=False)
        for key in ("r1r2", "piecewise", "piecewise-3", "piecewise-4")
    }
    J = {k: f.J for k, f in fits.items()}  # type: ignore[union-attr]
    tol = 1e-9 * J["r1r2"]
    assert J["piecewise-4"] <= J["piecewise"] + tol
    for key in ("piecewise", "piecewise-3", "piecewise-4"):
        assert J[key] <= J["r1r2"] + tol, key
    # A comparison's fits set aside their own outliers (not the r2r4 reference's):
    # r1r2's are those of its own robust fit; on the corners every fit kept (what
    # GAIC compares) a contained space still never ends worse.
    comparison = calibrate(views, (640, 480), "all")
    fits_all = comparison.fits  # type: ignore[union-attr]
    own = calibrate(views, (640, 480), "r1r2")
    assert np.array_equal(fits_all["r1r2"].outlier_mask, own.outlier_mask)  # type: ignore[union-attr]
    kept = np.logical_and.reduce([~f.outlier_mask for f in fits_all.values()])
    Jc = {k: float(np.sum(f.residuals[kept] ** 2)) for k, f in fits_all.items()}
    assert Jc["piecewise-4"] <= Jc["piecewise"] * (1 + 1e-3)
    assert Jc["piecewise-3"] <= Jc["r1r2"] * (1 + 1e-3)


@pytest.mark.parametrize("model_key", ["r2r4", "piecewise"])
def test_refits_end_at_the_optimum_of_the_final_inliers(model_key: str) -> None:
    # The rounds' refits are warm-started Gauss-Newton steps, the intermediate ones
    # cut short: the end must still be the optimum on the final inlier set.
    # Reference: scipy's least_squares (MINPACK LM, dense Jacobian) on those
    # inliers, from the robust fit's own solution.
    import scipy.optimize

    from calib.calibration.refine import Problem, Refinement

    truth = make_model("r2r4", {"k1": -0.25, "k2": 0.08})
    cam = chessboard_camera(truth, views=10)
    rng = np.random.default_rng(21)
    dirty, _ = _moved(cam.views(NOISE_PX, rng), 0.03, rng)
    fit = calibrate(dirty, cam.image_size, model_key)
    assert isinstance(fit, CalibrationResult) and fit.n_outliers > 0
    assert fit.convergence.success
    options = {"segments": 2} if model_key == "piecewise" else {}
    model_id = "piecewise" if model_key == "piecewise" else model_key
    problem = Refinement(
        Problem.build(dirty, cam.image_size), model_id, options, inliers=~fit.outlier_mask
    )
    x = problem.pack(
        fit.intrinsics,
        np.array([fit.model.params[n] for n in problem.cls.param_names_for(**options)]),
        np.array([v.rvec for v in fit.views]),
        np.array([v.tvec for v in fit.views]),
    )
    assert float(np.sum(problem.residuals(x) ** 2)) == pytest.approx(fit.J, rel=1e-12)
    reference = scipy.optimize.least_squares(
        problem.residuals,
        x,
        jac=lambda v: sparse_jacobian(problem, v).toarray(),
        method="lm",
        ftol=1e-15,
        xtol=1e-15,
        gtol=1e-15,
    )
    cost = 0.5 * fit.J
    assert cost == pytest.approx(reference.cost, rel=1e-9)
    for name in ("alpha", "beta", "u0", "v0", "gamma"):
        ref = problem.full_globals(reference.x)[INTRINSIC_NAMES.index(name)]
        assert abs(getattr(fit.intrinsics, name) - ref) < 1e-3 * fit.std[name], name


def test_an_unconverged_first_fit_is_not_judged() -> None:
    # Two evaluations cannot converge from the initial estimate: the corners are
    # then not judged on residuals that are not an optimum's, and the fit says so.
    truth = make_model("r2r4", {"k1": -0.25, "k2": 0.08})
    cam = chessboard_camera(truth, views=10)
    rng = np.random.default_rng(21)
    dirty, _ = _moved(cam.views(NOISE_PX, rng), 0.03, rng)
    short = calibrate(dirty, cam.image_size, "r2r4", max_nfev=2)
    full = calibrate(dirty, cam.image_size, "r2r4")
    assert isinstance(short, CalibrationResult) and isinstance(full, CalibrationResult)
    assert not short.convergence.success and short.n_outliers == 0
    assert full.convergence.success and full.n_outliers > 0
