"""Differences between calibrations: known drifts, real halves, different cameras.

Independent references: for a pinhole camera with the principal point at the
image centre a focal change by s moves every pixel radially by (s - 1) times
its distance from the centre, and by symmetry no rotation helps; otherwise the
best rotation is found by scipy's ``Rotation.align_vectors`` on the same rays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.calibration import CalibrationResult, calibrate
from calib.camera import Intrinsics, pixel_grid
from calib.checks.diff import projection_diff
from calib.errors import InvalidInputError
from calib.models import make_model
from calib.points import project_points
from calib.profiles import Profile
from calib.simulate import chessboard_camera
from calib.targets import ChessboardTarget, detect_images, load_image, views_from_detections

SIZE = (1920, 1080)
PINHOLE = make_model("r2r4", {"k1": 0.0, "k2": 0.0})
LENS = make_model("r2r4", {"k1": -0.25, "k2": 0.08})


def _profile(f: float, u0: float, v0: float, model=PINHOLE) -> Profile:
    return Profile(Intrinsics(f, 0.0, f, u0, v0), model, SIZE)


def test_identical_profiles_do_not_differ() -> None:
    p = _profile(1000.0, 959.5, 539.5, LENS)
    d = projection_diff(p, p)
    assert d.stats()["max"] < 1e-9
    assert d.fit_region == "image"  # these profiles carry no coverage


def test_focus_change_of_known_size_is_found() -> None:
    a = _profile(1000.0, 959.5, 539.5)
    b = _profile(1010.0, 959.5, 539.5)  # focal length +1 %
    d = projection_diff(a, b, grid=(41, 23))
    expected = 0.01 * np.hypot(d.pixels[..., 0] - 959.5, d.pixels[..., 1] - 539.5)
    np.testing.assert_allclose(d.difference, expected, atol=1e-6)
    assert d.stats()["max"] == pytest.approx(0.01 * np.hypot(959.5, 539.5), rel=1e-6)


@pytest.mark.parametrize(
    ("b_camera", "model"),
    [
        ((1000.0, 967.5, 533.5), LENS),
        ((1000.0, 967.5, 533.5), PINHOLE),
        ((985.0, 959.5, 539.5), LENS),
    ],
    ids=["principal-point-lens", "principal-point-pinhole", "focus-lens"],
)
def test_matches_an_independent_rotation_fit(b_camera: tuple[float, float, float], model) -> None:
    a = _profile(1000.0, 959.5, 539.5, model)
    b = _profile(*b_camera, model)
    d = projection_diff(a, b, grid=(31, 17))
    px = pixel_grid(SIZE, 31, 17).reshape(-1, 2)

    def rays(p: Profile) -> np.ndarray:
        xy, ok = p.model.undistort(p.intrinsics.normalized_from_pixels(px))
        assert ok.all()
        w = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        return w / np.linalg.norm(w, axis=1, keepdims=True)

    R, _ = Rotation.align_vectors(rays(b), rays(a))
    landed = project_points(R.apply(rays(a)), np.zeros(3), np.zeros(3), b.intrinsics, b.model)
    expected = np.linalg.norm(landed - px, axis=1).reshape(17, 31)
    np.testing.assert_allclose(d.difference, expected, atol=1e-6)
    if b_camera[0] == 1000.0:
        # An (8, -6) px principal-point shift (10 px) is mostly a rotation; not all.
        assert 0.01 < d.stats()["median"] < 10.0


def test_resized_profile_compares_at_one_size() -> None:
    a = _profile(1000.0, 959.5, 539.5, LENS)
    half = Profile(Intrinsics(500.0, 0.0, 500.0, 479.5, 269.5), LENS, (960, 540))
    assert projection_diff(a, half).stats()["max"] < 1e-6  # the same camera at half size


def test_rejects_bad_size_and_disjoint_cameras() -> None:
    a = _profile(1000.0, 959.5, 539.5, LENS)
    with pytest.raises(InvalidInputError, match="size"):
        projection_diff(a, a, size=(0, 10))
    folding = make_model("r2r4", {"k1": -3.0, "k2": 0.0})  # r f(r) turns over at r = 1/3
    wild = _profile(1000.0, 959.5, 539.5, folding)
    far = _profile(5.0, 959.5, 539.5, folding)  # valid within 1.1 px of the centre only
    with pytest.raises(InvalidInputError, match="valid in both"):
        projection_diff(wild, far)


def _fit(views, size, model: str = "r2r4") -> Profile:
    result = calibrate(views, size, model)
    assert isinstance(result, CalibrationResult)
    return result.to_profile()


def test_different_virtual_cameras_differ_by_many_pixels() -> None:
    one = chessboard_camera(make_model("r2r4", {"k1": -0.3, "k2": 0.1}))
    two = chessboard_camera(make_model("r2r4", {"k1": -0.1, "k2": 0.0}), focal=600.0)
    rng = np.random.default_rng(5)
    a, b = (_fit(c.views(0.2, rng), c.image_size) for c in (one, two))
    a2 = _fit(one.views(0.2, rng), one.image_size)
    d = projection_diff(a, b)
    same = projection_diff(a, a2)
    assert d.fit_region == same.fit_region == "coverage"
    assert d.stats(d.covered)["median"] > 5.0
    # two noisy calibrations of one camera: within a few predicted sigma (~0.46 px here)
    assert same.stats(same.covered)["median"] < 1.0


@pytest.mark.realdata
def test_disjoint_halves_of_a_real_set_differ_by_a_fraction_of_a_pixel(shared_data: Path) -> None:
    paths = sorted((shared_data / "opencv-left").glob("left*.jpg"))
    board = ChessboardTarget((9, 6), 1.0)
    detections = detect_images([(p.name, load_image(p)) for p in paths], board)
    views, _ = views_from_detections(detections, board)
    assert len(views) == 13
    size = detections[0].image_size
    even, odd = _fit(views[0::2], size), _fit(views[1::2], size)  # 7 and 6 images
    d = projection_diff(even, odd)
    covered = d.stats(d.covered)
    # Measured: median 0.87, max 1.55 px over the data region (2.6 px at the image
    # corners, which no corner of either half reached).
    assert d.fit_region == "coverage"
    assert covered["median"] is not None and covered["median"] < 1.0
    assert covered["max"] is not None and covered["max"] < 2.0
    assert d.stats()["max"] > covered["max"]  # extrapolation is worse than the data region
