"""Virtual cameras of model.md section 7, the trials table, straight lines, rendering."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from calib.calibration import CalibrationResult, calibrate
from calib.errors import InvalidParameterError
from calib.models import make_model
from calib.simulate import (
    chessboard_camera,
    largest_radius,
    radial_error,
    rotation_zyz,
    straight_lines,
    target_grid,
    virtual_camera,
    wide_angle_camera,
)
from calib.targets import ChessboardTarget, View, board_points
from calib.trials import run_trials
from tests.support.boards import render_chessboard


def test_rotation_zyz_is_rz_ry_rz() -> None:
    a, b, c = 0.3, -0.7, 1.1
    R = rotation_zyz(a, b, c)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # Rz(a) Ry(b) Rz(c) applied to the z axis only sees Ry(b) then Rz(a).
    z = R @ np.array([0.0, 0.0, 1.0])
    expected = [math.cos(a) * math.sin(b), math.sin(a) * math.sin(b), math.cos(b)]
    np.testing.assert_allclose(z, expected, atol=1e-15)


def test_target_grid_is_256_points_on_20_units() -> None:
    pts = target_grid()
    assert pts.shape == (256, 3)
    assert pts[:, :2].min() == 0.0 and pts[:, :2].max() == 20.0
    assert np.all(pts[:, 2] == 0)


@pytest.mark.parametrize("number", [1, 2])
def test_virtual_cameras_see_the_target_in_front(number: int) -> None:
    cam = virtual_camera(number)
    w, h = cam.image_size
    for r, t, uv in zip(cam.rvecs, cam.tvecs, cam.project(), strict=True):
        Xc = cam.object_points @ cv2.Rodrigues(r)[0].T + t
        assert np.all(Xc[:, 2] > 0)
        assert uv.min() > 0 and np.all(uv.max(axis=0) < [w, h])


def test_camera2_negation_is_the_seed_projection() -> None:
    # The seed's pose (R, t) puts the target at Z_c < 0; projecting -X_c (model.md 7)
    # must equal our proper-rotation version.
    cam = virtual_camera(2)
    a, b, c, tx, ty, tz = -1.89, 2.83, -1.95, 12.16, -12.64, -31.90
    Xc = -(cam.object_points @ rotation_zyz(a, b, c).T + np.array([tx, ty, tz]))
    xy = Xc[:, :2] / Xc[:, 2:]
    seed = cam.intrinsics.pixels_from_normalized(cam.model.distort(xy))
    np.testing.assert_allclose(cam.project()[0], seed, atol=1e-9)


def test_camera1_truth_is_as_stated() -> None:
    cam = virtual_camera(1)
    assert cam.intrinsics.K.tolist() == [[200, 0.5, 110], [0, 200, 110], [0, 0, 1]]
    assert cam.model.params == {"k1": -0.22, "k2": 0.19}
    assert cam.noise == 0.5 and virtual_camera(2).noise == 0.25
    with pytest.raises(InvalidParameterError):
        virtual_camera(3)


def test_views_need_a_generator_for_noise() -> None:
    with pytest.raises(InvalidParameterError, match="rng"):
        virtual_camera(1).views(0.5)


def test_radial_error() -> None:
    a = make_model("r2r4", {"k1": -0.2, "k2": 0.1})
    assert radial_error(a, a, 0.8) == 0.0
    b = make_model("r2r4", {"k1": -0.2, "k2": 0.11})
    # |f_a - f_b| = 0.01 r^4, largest at r = 0.8
    assert radial_error(a, b, 0.8) == pytest.approx(0.01 * 0.8**4)


def test_straight_lines_exact_for_the_truth_and_bowed_for_no_distortion() -> None:
    cam = virtual_camera(1)
    exact = straight_lines(cam, cam.intrinsics, cam.model)
    assert exact["max_deviation_px"] < 1e-8 and exact["max_bow_px"] < 1e-8
    none = straight_lines(cam, cam.intrinsics, make_model("r2r4"))
    assert none["max_bow_px"] > 1.0  # the truth's barrel distortion left in


def test_run_trials_table() -> None:
    cam = virtual_camera(1)
    report = run_trials(cam, trials=2, seed=5, fits=["r2r4", "piecewise"])
    assert set(report.stats) == {"r2r4", "piecewise"}
    r2r4 = report.stats["r2r4"]
    # RMS of sigma = 0.5 px noise on two coordinates is ~0.5 sqrt(2)
    assert r2r4.mean["rms"] == pytest.approx(0.5 * math.sqrt(2), rel=0.05)
    assert r2r4.mean["alpha"] == pytest.approx(200.0, rel=0.02)
    assert r2r4.mean["k1"] == pytest.approx(-0.22, abs=0.02)
    assert r2r4.mean["f_error"] < 0.01
    assert report.stats["piecewise"].mean["max_deviation_px"] < 5.0
    assert sum(report.gaic_wins.values()) == 2
    table = report.table()
    assert table.count("\n") == 3 and "| r2r4 |" in table
    again = run_trials(cam, trials=2, seed=5, fits=["r2r4", "piecewise"])
    assert again.stats["r2r4"].mean == r2r4.mean  # seeded: reproducible
    d = report.to_dict()
    assert d["fits"]["r2r4"]["mean"]["rms"] == r2r4.mean["rms"]


def test_rendered_chessboard_calibrates_to_the_truth() -> None:
    cam = chessboard_camera(make_model("r2r4"), views=6)
    # The truth's r2 is the board's largest radius, so the fit's family contains it.
    truth = make_model("piecewise", {"f1": 0.975, "d1": -0.07, "f2": 0.93}, r2=largest_radius(cam))
    cam = replace(cam, model=truth)
    rng = np.random.default_rng(0)
    image = render_chessboard(cam, 0, (9, 6), 25.0, blur_sigma=0.7, noise_sigma=2.0, rng=rng)
    assert image.shape == (480, 640) and image.dtype == np.uint8
    assert image.min() < 60 and image.max() > 200
    views = []
    for i in range(6):
        im = render_chessboard(cam, i, (9, 6), 25.0, blur_sigma=0.5)
        det = ChessboardTarget((9, 6), 25.0).detect(im, f"v{i}")
        assert det.corners is not None
        views.append(View(det.name, board_points((9, 6), 25.0), det.corners))
    fit = calibrate(views, cam.image_size, "piecewise")
    assert isinstance(fit, CalibrationResult)
    assert fit.rms < 0.1
    assert fit.intrinsics.alpha == pytest.approx(560.0, rel=2e-3)
    assert fit.intrinsics.u0 == pytest.approx(319.5, abs=1.0)
    assert fit.r2 == pytest.approx(truth.options["r2"], rel=2e-3)
    # f(r) itself, over the radius the board covered: corner noise of ~0.04 px
    # leaves ~1e-4 (measured 1.5e-4).
    assert radial_error(fit.model, truth, fit.r_points) < 1e-3
    lines = straight_lines(cam, fit.intrinsics, fit.model)
    assert lines["max_bow_px"] < 0.5


def test_render_rejects_bad_options() -> None:
    cam = chessboard_camera(make_model("r2r4"), views=3)
    with pytest.raises(InvalidParameterError):
        render_chessboard(cam, 0, (9, 6), 25.0, supersample=0)
    with pytest.raises(InvalidParameterError, match="rng"):
        render_chessboard(cam, 0, (9, 6), 25.0, noise_sigma=1.0)


@pytest.mark.parametrize("field", [140.0, 160.0])
def test_wide_angle_camera_is_opencv_fisheye_over_its_field(field: float) -> None:
    cam = wide_angle_camera(field)
    w, h = cam.image_size
    K, D = cam.intrinsics.K, cam.model.vector.reshape(4, 1)
    # the image corner pixel is field / 2 off the axis through the truth
    corner = cam.intrinsics.normalized_from_pixels(np.array([w - 1.0, h - 1.0]))
    ray, ok = cam.model.undistort_rays(corner)
    assert ok and math.degrees(math.acos(ray[2])) == pytest.approx(field / 2, abs=1e-6)
    reach = 0.0
    for r, t, uv in zip(cam.rvecs, cam.tvecs, cam.project(), strict=True):
        # the projection is OpenCV's own fisheye projection
        ref, _ = cv2.fisheye.projectPoints(cam.object_points.reshape(-1, 1, 3), r, t, K, D)
        np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-9)
        assert uv.min() > 0 and np.all(uv.max(axis=0) < [w - 1, h - 1])  # whole boards
        Xc = cam.object_points @ cv2.Rodrigues(r)[0].T + t
        reach = max(
            reach, float(np.degrees(np.arctan2(np.hypot(Xc[:, 0], Xc[:, 1]), Xc[:, 2]).max()))
        )
    # the boards aimed into the image corners reach the outer field
    assert reach > 0.9 * field / 2


def test_wide_angle_camera_refuses_a_field_beyond_its_lens() -> None:
    with pytest.raises(InvalidParameterError, match="field_deg"):
        wide_angle_camera(400.0)
