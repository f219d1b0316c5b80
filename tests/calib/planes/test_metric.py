"""Metric maps and images: the top view of a plane, against a rendered board and the map convention.

The rendered check is independent of the maps: the simulator draws the board on the
plane through the true lens (calib.simulate.render_targets), the board is detected,
its plane estimated with a calibrated profile, and OpenCV's own chessboard detector
finds the corners in the top view, where the squares must be square / s pixels apart
and the rows straight to the detection noise.
"""

from __future__ import annotations

from functools import cache

import cv2
import numpy as np
import pytest

from calib.errors import InputTooLargeError, InvalidInputError, InvalidParameterError
from calib.maps import OUTSIDE
from calib.planes import (
    MAX_METRIC_PIXELS,
    Plane,
    estimate_plane,
    metric_image,
    metric_maps,
    metric_size,
    plane_to_pixels,
)
from calib.planes.metric import valid_rectangle
from calib.profiles import Profile
from tests.support import planes as sim

SCALE = 0.25  # mm per pixel: 100 px a square
REGION = (-37.5, -37.5, 237.5, 162.5)  # the board's corners (0..200 x 0..125 mm) and a square


@cache
def _rendered() -> tuple[Profile, Plane, np.ndarray]:
    rng = np.random.default_rng(5)
    profile = sim.calibrated(0.2, rng).to_profile()
    image = sim.plane_image(rng)
    detection = sim.TARGET.detect(image)
    assert detection.ok
    plane = estimate_plane(
        profile, sim.TARGET.object_points_of(detection), detection.corners, target=sim.TARGET
    )
    return profile, plane, image


def test_rendered_board_shows_its_squares_at_square_over_s() -> None:
    profile, plane, image = _rendered()
    top = metric_image(profile, plane, image, SCALE, REGION)
    assert top.shape == (800, 1100)
    found, corners = cv2.findChessboardCornersSB(top, sim.PATTERN, cv2.CALIB_CB_ACCURACY)
    assert found
    c = corners.reshape(sim.PATTERN[1], sim.PATTERN[0], 2).astype(np.float64)
    # where the plane's frame puts them: (X - X0) / s, in the detector's order
    expected = (plane.object_points[:, :2] - np.array(REGION[:2])) / SCALE
    expected = expected.reshape(sim.PATTERN[1], sim.PATTERN[0], 2)
    if np.abs(c - expected).max() > np.abs(c[::-1, ::-1] - expected).max():
        c = c[::-1, ::-1]  # OpenCV numbers the top view from the other end
    # Measured: positions within 0.23 px (RMS 0.08), spacing 100.02 px, rows straight
    # to 0.04 px RMS (0.1 px at most) with 2 grey levels of image noise.
    assert np.abs(c - expected).max() < 0.5
    spacing = np.concatenate(
        [np.diff(c[..., 0], axis=1).ravel(), np.diff(c[..., 1], axis=0).ravel()]
    )
    assert np.mean(np.abs(spacing)) == pytest.approx(sim.SQUARE_MM / SCALE, rel=2e-3)
    straightness = []
    for row in c:  # residuals of a line fitted to each row
        A = np.stack([row[:, 0], np.ones(len(row))], axis=1)
        coef, *_ = np.linalg.lstsq(A, row[:, 1], rcond=None)
        straightness.append(row[:, 1] - A @ coef)
    assert np.sqrt(np.mean(np.square(straightness))) < 0.1


def test_map_entries_are_the_plane_points_pixels() -> None:
    # Output (c, r) samples the raw pixel of plane point (X0 + c s, Y0 + r s).
    profile, plane, _ = _rendered()
    region = (-30.0, -20.0, 250.0, 160.0)
    tables = metric_maps(profile, plane, 2.0, region)
    assert tables.map1.shape == (90, 140)
    r, c = np.mgrid[0:90:7, 0:140:9]
    points = np.stack([region[0] + 2.0 * c, region[1] + 2.0 * r], axis=-1)
    pixels = plane_to_pixels(profile, plane, points, sources=()).points
    got = np.stack([tables.map1[r, c], tables.map2[r, c]], axis=-1)
    np.testing.assert_allclose(got, pixels, atol=1e-4)  # float32 tables
    inside = (pixels >= -1e-3).all(axis=-1) & (pixels <= np.array([639, 479]) + 1e-3).all(axis=-1)
    np.testing.assert_array_equal(tables.valid[r, c], inside)
    np.testing.assert_allclose(tables.camera_matrix, [[2, 0, -30], [0, 2, -20], [0, 0, 1]])


def test_map_types_hold_the_same_sources() -> None:
    profile, plane, _ = _rendered()
    ref = metric_maps(profile, plane, 1.0, REGION)
    pair = metric_maps(profile, plane, 1.0, REGION, "float32x2")
    np.testing.assert_array_equal(pair.map1, np.stack([ref.map1, ref.map2], axis=-1))
    assert pair.map2 is None
    fixed = metric_maps(profile, plane, 1.0, REGION, "fixed16")
    # OpenCV's fixed-point layout: whole pixels in map1, the 1/32 px fraction's
    # index (row * 32 + column) in map2
    u = fixed.map1[..., 0] + (fixed.map2 % 32) / 32.0
    v = fixed.map1[..., 1] + (fixed.map2 // 32) / 32.0
    assert np.abs(u - ref.map1).max() <= 1 / 64 + 1e-6
    assert np.abs(v - ref.map2).max() <= 1 / 64 + 1e-6
    np.testing.assert_array_equal(fixed.valid, ref.valid)


def test_entries_without_a_source_are_outside() -> None:
    # A plane seen at a grazing angle: part of the region is behind the camera.
    profile = sim.true_profile()
    obj = sim.TARGET.object_points()
    rvec, tvec = np.array([1.35, 0.0, 0.0]), np.array([-100.0, 0.0, 300.0])
    from calib.points import project_points

    plane = estimate_plane(
        profile, obj, project_points(obj, rvec, tvec, profile.intrinsics, profile.model)
    )
    tables = metric_maps(profile, plane, 10.0, (-2000, -2000, 2000, 2000))
    behind = tables.map1 == OUTSIDE
    assert behind.any() and not tables.valid[behind].any()
    x, y, w, h = tables.roi
    assert w > 0 and h > 0 and tables.valid[y : y + h, x : x + w].all()


def test_size_rounds_the_region() -> None:
    assert metric_size(1.0, (0, 0, 10.4, 5.6)) == (10, 6)
    assert metric_size(0.5, [-1, -1, 1, 1]) == (4, 4)


@pytest.mark.parametrize(
    ("scale", "region", "message"),
    [
        (0.0, REGION, "mm_per_pixel must be a finite number > 0"),
        (-1.0, REGION, "mm_per_pixel must be a finite number > 0"),
        (float("nan"), REGION, "mm_per_pixel"),
        (1.0, (10, 0, 0, 10), "X1 > X0"),
        (1.0, (0, 0, 10, 0), "X1 > X0 and Y1 > Y0"),
        (1.0, (0, 0, 10), "four finite numbers"),
        (10.0, (0, 0, 4, 4), "under one pixel"),
    ],
)
def test_refuses_bad_scales_and_regions(scale: float, region: tuple, message: str) -> None:
    profile, plane, _ = _rendered()
    with pytest.raises(InvalidParameterError, match=message):
        metric_maps(profile, plane, scale, region)


def test_refuses_a_map_over_the_bound() -> None:
    profile, plane, _ = _rendered()
    with pytest.raises(InputTooLargeError, match=f"over the limit of {MAX_METRIC_PIXELS} pixels"):
        metric_maps(profile, plane, 0.01, (0, 0, 100, 100))  # 10000 x 10000
    with pytest.raises(InputTooLargeError, match="over the limit of 1000 pixels"):
        metric_maps(profile, plane, 1.0, (0, 0, 100, 100), max_pixels=1000)
    with pytest.raises(InputTooLargeError, match="32767 a side"):
        metric_maps(profile, plane, 0.001, (0, 0, 40, 0.01))


def test_refuses_an_image_of_another_size() -> None:
    profile, plane, image = _rendered()
    with pytest.raises(InvalidInputError, match="the image is 320x240"):
        metric_image(profile, plane, image[::2, ::2].copy(), SCALE, REGION)


def test_valid_rectangle_is_valid_throughout() -> None:
    h, w = 120, 200
    yy, xx = np.mgrid[0:h, 0:w]
    mask = (xx - 90) ** 2 / 80**2 + (yy - 60) ** 2 / 50**2 <= 1
    x, y, rw, rh = valid_rectangle(mask)
    assert mask[y : y + rh, x : x + rw].all()
    # the largest rectangle inside an ellipse holds 2/pi of its area; the greedy one most of that
    assert rw * rh > 0.55 * (2 / np.pi) * mask.sum()
    assert valid_rectangle(np.zeros((5, 5), bool)) == (0, 0, 0, 0)
    assert valid_rectangle(np.ones((5, 7), bool)) == (0, 0, 7, 5)
