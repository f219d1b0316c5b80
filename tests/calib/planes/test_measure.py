"""Pixels to plane millimetres and back, and their 1 sigma, against independent computations.

- Accuracy: on the scene of tests/support/planes.py (a camera over a conveyor, a 3 mm
  board on it) the mm of known conveyor points are compared with what OpenCV's own
  path reaches on the same data: ``cv2.calibrateCamera`` on the same noisy calibration
  views, ``cv2.solvePnP`` on the same noisy plane view, the thickness added and the
  back-projection (``cv2.undistortPoints`` iterated to convergence, ray-plane
  intersection) done here by hand.
- Uncertainty: the predicted sigma against Monte Carlo over repeated calibrations and
  plane views (fresh noise each), and over plane views alone with the profile held.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.errors import InvalidInputError, InvalidParameterError
from calib.models import MODELS
from calib.planes import (
    estimate_plane,
    lengths_on_plane,
    mm_per_pixel,
    pixels_to_plane,
    plane_to_pixels,
)
from calib.planes.plane import Plane
from calib.points import project_points
from calib.profiles import Profile
from tests.support import planes as sim
from tests.support.lenses import HD, HD_SIZE, sample_model

NOISE = 0.3  # px, every corner of every view
TRIALS = 40  # relative standard error of a standard deviation: 1 / sqrt(2 * 40) = 11 %


def _opencv_mm(views: list, plane_pixels: np.ndarray, query: np.ndarray) -> np.ndarray:
    """OpenCV's own path: calibrateCamera, solvePnP, thickness, back-projection by hand."""
    obj = [v.object_points.astype(np.float32) for v in views]
    img = [v.image_points.astype(np.float32) for v in views]
    flags = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST  # the truth's model, r2r4
    _, K, dist, _, _ = cv2.calibrateCamera(
        obj, img, sim.camera().image_size, None, None, flags=flags
    )
    ok, rvec, tvec = cv2.solvePnP(sim.TARGET.object_points(), plane_pixels, K, dist)
    assert ok
    R = cv2.Rodrigues(rvec)[0]
    n, t = R[:, 2], tvec.ravel()
    t = t + np.sign(n @ t) * sim.THICKNESS_MM * n
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    xy = cv2.undistortPoints(query.reshape(-1, 1, 2), K, dist, None, None, None, criteria)
    rays = np.concatenate([xy.reshape(-1, 2), np.ones((len(query), 1))], axis=1)
    cam = rays * ((n @ t) / (rays @ n))[:, None]
    return ((cam - t) @ R)[:, :2]


def _trials(n: int, seed: int) -> list[tuple[Profile, Plane, list]]:
    out = []
    for k in range(n):
        rng = np.random.default_rng(seed + k)
        views = sim.camera().views(NOISE, np.random.default_rng(seed + k))
        fit = sim.calibrated(NOISE, rng)  # the same draws as `views`
        assert np.array_equal(fit.image_points, np.concatenate([v.image_points for v in views]))
        pixels = sim.board_pixels() + rng.normal(0.0, NOISE, (len(sim.TARGET.object_points()), 2))
        profile = fit.to_profile()
        plane = estimate_plane(
            profile,
            sim.TARGET.object_points(),
            pixels,
            thickness=sim.THICKNESS_MM,
            target=sim.TARGET,
        )
        out.append((profile, plane, views))
    return out


@pytest.fixture(scope="module")
def trials() -> list[tuple[Profile, Plane, list]]:
    return _trials(TRIALS, seed=100)


def test_mm_within_what_opencv_reaches(trials: list) -> None:
    truth, query = sim.conveyor_points(), sim.conveyor_pixels()
    ours, theirs = [], []
    for profile, plane, views in trials:
        got = pixels_to_plane(profile, plane, query, sources=())
        assert got.valid.all()
        ours.append(np.sqrt(np.mean(np.sum((got.points - truth) ** 2, axis=1))))
        mm = _opencv_mm(views, plane.pixels, query)
        theirs.append(np.sqrt(np.mean(np.sum((mm - truth) ** 2, axis=1))))
    # Measured: 0.119 mm (ours) and 0.116 mm (OpenCV) RMS over the 35 points and 40
    # trials; ours fits the skew too (OpenCV cannot), a little more variance.
    assert np.mean(ours) <= 1.1 * np.mean(theirs), (np.mean(ours), np.mean(theirs))
    assert np.mean(ours) < 0.25


def test_sigma_matches_monte_carlo(trials: list) -> None:
    query = sim.conveyor_pixels()
    measured = np.array([pixels_to_plane(p, q, query).points for p, q, _ in trials])
    predicted = np.array([pixels_to_plane(p, q, query).sigma for p, q, _ in trials])
    ratio = np.median(predicted, axis=0) / np.std(measured, axis=0, ddof=1)
    assert 0.8 < np.median(ratio) < 1.25, np.median(ratio)  # measured 1.04


def test_pixel_sigma_matches_monte_carlo(trials: list) -> None:
    # Where the known conveyor points appear, through each trial's profile and plane.
    points = sim.conveyor_points()
    measured = np.array([plane_to_pixels(p, q, points).points for p, q, _ in trials])
    predicted = np.array([plane_to_pixels(p, q, points).sigma for p, q, _ in trials])
    ratio = np.median(predicted, axis=0) / np.std(measured, axis=0, ddof=1)
    assert 0.8 < np.median(ratio) < 1.25, np.median(ratio)


def test_pose_sigma_matches_monte_carlo_with_the_profile_held(trials: list) -> None:
    profile = trials[0][0]
    rng = np.random.default_rng(9)
    query = sim.conveyor_pixels()
    measured, predicted = [], []
    for _ in range(200):
        pixels = sim.board_pixels() + rng.normal(0.0, NOISE, (len(sim.TARGET.object_points()), 2))
        plane = estimate_plane(profile, sim.TARGET.object_points(), pixels, thickness=3.0)
        measured.append(pixels_to_plane(profile, plane, query, sources=()).points)
        predicted.append(pixels_to_plane(profile, plane, query, sources=("pose",)).sigma)
    ratio = np.median(predicted, axis=0) / np.std(measured, axis=0, ddof=1)
    assert 0.85 < np.median(ratio) < 1.15, np.median(ratio)


def test_pixel_noise_source_matches_monte_carlo(trials: list) -> None:
    profile, plane, _ = trials[0]
    rng = np.random.default_rng(5)
    query = sim.conveyor_pixels()
    noisy = query + rng.normal(0.0, 0.5, (400, *query.shape))
    measured = pixels_to_plane(profile, plane, noisy, sources=()).points
    predicted = pixels_to_plane(profile, plane, query, sources=("pixel",), pixel_sigma_px=0.5)
    assert predicted.sigma is not None
    ratio = predicted.sigma / np.std(measured, axis=0, ddof=1)
    assert 0.85 < np.median(ratio) < 1.15, np.median(ratio)


def test_round_trip_and_shapes(trials: list) -> None:
    profile, plane, _ = trials[0]
    query = sim.conveyor_pixels().reshape(5, 7, 2)
    mm = pixels_to_plane(profile, plane, query)
    assert mm.points.shape == (5, 7, 2) and mm.valid.shape == (5, 7)
    assert mm.covariance is not None and mm.covariance.shape == (5, 7, 2, 2)
    assert mm.sources == ("profile", "pose")
    back = plane_to_pixels(profile, plane, mm.points, sources=())
    np.testing.assert_allclose(back.points, query, atol=1e-9)
    assert back.sigma is None


def test_masks_rays_that_miss_the_plane() -> None:
    # A plane seen at a grazing angle: its horizon crosses the image; pixels above it
    # look away from the plane (the ray meets it behind the camera).
    profile = sim.true_profile()
    R = cv2.Rodrigues(np.array([1.35, 0.0, 0.0]))[0]
    obj = sim.TARGET.object_points()
    t = np.array([-100.0, 0.0, 300.0])
    pixels = project_points(obj, cv2.Rodrigues(R)[0], t, profile.intrinsics, profile.model)
    plane = estimate_plane(profile, obj, pixels)
    horizon_up = np.array([[320.0, 0.0], [320.0, 479.0]])
    got = pixels_to_plane(profile, plane, horizon_up, sources=("pose",))
    assert got.valid.tolist().count(False) == 1
    bad = ~got.valid
    assert np.isnan(got.points[bad]).all() and np.isnan(got.sigma[bad]).all()
    assert np.isfinite(got.points[~bad]).all()


def test_mm_per_pixel_matches_the_projected_area() -> None:
    profile = sim.true_profile()
    plane = estimate_plane(profile, sim.TARGET.object_points(), sim.board_pixels())
    centre = pixels_to_plane(profile, plane, [[319.5, 239.5]], sources=()).points[0]
    # Independent: a 0.1 mm square around the centre's plane point, projected.
    square = centre + 0.05 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
    px = project_points(
        np.concatenate([square, np.zeros((4, 1))], axis=1),
        plane.rvec,
        plane.tvec,
        profile.intrinsics,
        profile.model,
    )
    d1, d2 = px[2] - px[0], px[3] - px[1]
    area = 0.5 * abs(d1[0] * d2[1] - d1[1] * d2[0])  # of a quadrilateral, by its diagonals
    assert mm_per_pixel(profile, plane) == pytest.approx(0.1 / np.sqrt(area), rel=1e-4)


def test_profile_without_covariance_says_to_recalibrate() -> None:
    profile = sim.true_profile()  # no covariance, as a YAML import
    plane = estimate_plane(profile, sim.TARGET.object_points(), sim.board_pixels())
    with pytest.raises(InvalidInputError, match="recalibrate"):
        pixels_to_plane(profile, plane, sim.conveyor_pixels())
    with pytest.raises(InvalidInputError, match="recalibrate"):
        plane_to_pixels(profile, plane, sim.conveyor_points())
    assert pixels_to_plane(profile, plane, sim.conveyor_pixels(), sources=("pose",)).valid.all()


def test_refuses_a_plane_of_another_camera() -> None:
    profile = sim.true_profile()
    plane = estimate_plane(profile, sim.TARGET.object_points(), sim.board_pixels())
    other = Profile(profile.intrinsics, profile.model, (1280, 960))
    with pytest.raises(InvalidInputError, match="640x480 images but the profile is of a 1280x960"):
        pixels_to_plane(other, plane, sim.conveyor_pixels(), sources=())


def test_refuses_bad_sources() -> None:
    profile = sim.true_profile()
    plane = estimate_plane(profile, sim.TARGET.object_points(), sim.board_pixels())
    with pytest.raises(InvalidParameterError, match="sources"):
        pixels_to_plane(profile, plane, [[1.0, 2.0]], sources=("lens",))
    with pytest.raises(InvalidParameterError, match="sources"):
        plane_to_pixels(profile, plane, [[1.0, 2.0]], sources=("pixel",))
    with pytest.raises(InvalidParameterError, match="pixel_sigma_px"):
        pixels_to_plane(profile, plane, [[1.0, 2.0]], sources=("pixel",), pixel_sigma_px=-1.0)


def test_length_sigma_matches_monte_carlo(trials: list) -> None:
    # Lengths between conveyor points: their ends' errors are correlated (the pose and
    # the profile move both), so the sigma of a length is not that of its ends.
    query = sim.conveyor_pixels()
    a, b = query[:-7], query[7:]  # each point and the one a grid row further
    got = [lengths_on_plane(p, q, a, b) for p, q, _ in trials]
    measured = np.array([g.length for g in got])
    predicted = np.array([g.sigma for g in got])
    ratio = np.median(predicted, axis=0) / np.std(measured, axis=0, ddof=1)
    # measured 1.17 over these 40 trials, 1.01 over 150 others (sampling noise of 40)
    assert 0.8 < np.median(ratio) < 1.25, np.median(ratio)
    truth = np.linalg.norm(sim.conveyor_points()[7:] - sim.conveyor_points()[:-7], axis=1)
    assert np.abs(np.mean(measured, axis=0) - truth).max() < 0.1
    # independent of the mm of the ends: the same lengths by hand
    profile, plane, _ = trials[0]
    ends = pixels_to_plane(profile, plane, query, sources=()).points
    hand = np.linalg.norm(ends[7:] - ends[:-7], axis=1)
    np.testing.assert_allclose(got[0].length, hand, rtol=1e-12)
    # less than the ends' own sigma combined as if independent
    sig = pixels_to_plane(profile, plane, query).sigma
    assert got[0].sigma is not None and sig is not None
    assert np.median(got[0].sigma / np.hypot(sig[7:, 1], sig[:-7, 1])) < 1.0


@pytest.mark.parametrize("model_id", sorted(MODELS))
def test_every_model_measures_on_a_plane(model_id: str) -> None:
    # Through the lens's ray interface only: every registered model, wide-angle ones too,
    # estimates the plane from exact pixels and maps plane points to pixels and back.
    model = sample_model(model_id)
    profile = Profile(HD, model, HD_SIZE)
    obj = sim.TARGET.object_points()
    rvec, tvec = np.array([0.9, 0.2, 0.1]), np.array([-100.0, -60.0, 300.0])
    pixels = project_points(obj, rvec, tvec, HD, model)
    plane = estimate_plane(profile, obj, pixels)
    np.testing.assert_allclose(plane.rvec, rvec, atol=1e-8)
    np.testing.assert_allclose(plane.tvec, tvec, atol=1e-5)
    X, Y = np.meshgrid(np.linspace(-300, 500, 9), np.linspace(-2000, 400, 13))
    points = np.stack([X.ravel(), Y.ravel()], axis=1)
    q = plane_to_pixels(profile, plane, points, sources=())
    rays = np.concatenate([points, np.zeros((len(points), 1))], axis=1) @ plane.rotation.T
    angle = np.arccos((rays + plane.tvec)[:, 2] / np.linalg.norm(rays + plane.tvec, axis=1))
    # a plane point is seen exactly where the lens is valid at its angle from the axis
    np.testing.assert_array_equal(q.valid, angle <= model.valid_angle())
    # back from the pixels in the image, and (wide-angle lenses) from beyond 90 degrees
    # (far outside the image an iterative inverse, opencv5's, need not converge)
    inside = q.valid & np.all((q.points >= 0) & (q.points <= np.array(HD_SIZE) - 1), axis=1)
    wide = q.valid & (angle > np.pi / 2)
    assert inside.sum() > 20
    back = pixels_to_plane(profile, plane, q.points[inside | wide], sources=())
    assert back.valid.all()
    np.testing.assert_allclose(back.points, points[inside | wide], atol=1e-6)
