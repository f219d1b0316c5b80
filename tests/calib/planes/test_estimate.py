"""The plane's pose from one view, against the simulated truth and OpenCV's solvePnP.

The scene (tests/support/planes.py): a camera over a conveyor with a 3 mm board on it.
The references are the simulator's true poses, ``cv2.solvePnP`` on the same pixels with
the true camera as OpenCV coefficients (the same reprojection error minimised by
another implementation), and Monte Carlo over repeated noisy views for the covariance.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from calib.errors import InvalidInputError, InvalidParameterError, PlaneError, ShapeError
from calib.planes import Plane, estimate_plane, orientation_ambiguity, plane_change, refit_plane
from calib.points import project_points
from calib.simulate import VirtualCamera, render_targets
from calib.targets import ChessboardTarget, make_target
from tests.support import planes as sim


def _board() -> np.ndarray:
    return sim.TARGET.object_points()


def test_recovers_the_conveyor_under_the_board() -> None:
    # Exact pixels of the board's face, the true camera: the plane is the conveyor.
    plane = estimate_plane(
        sim.true_profile(), _board(), sim.board_pixels(), thickness=sim.THICKNESS_MM
    )
    truth = sim.scene()
    np.testing.assert_allclose(plane.rvec, truth.rvec, atol=1e-9)
    np.testing.assert_allclose(plane.tvec, truth.tvec, atol=1e-6)
    assert plane.rms_px < 1e-6 and plane.n_points == len(_board())
    face = estimate_plane(sim.true_profile(), _board(), sim.board_pixels())
    assert plane.distance_mm == pytest.approx(face.distance_mm + sim.THICKNESS_MM, abs=1e-6)


def test_matches_opencv_solvepnp_on_noisy_pixels() -> None:
    # r2r4 without skew is OpenCV's (k1, k2, 0, 0, 0): both minimise the same error.
    rng = np.random.default_rng(3)
    pixels = sim.board_pixels() + rng.normal(0.0, 0.5, (len(_board()), 2))
    plane = estimate_plane(sim.true_profile(), _board(), pixels)
    cam = sim.camera()
    dist = np.array([cam.model.params["k1"], cam.model.params["k2"], 0.0, 0.0, 0.0])
    ok, rvec, tvec = cv2.solvePnP(_board(), pixels, cam.intrinsics.K, dist)
    ok, rvec, tvec = cv2.solvePnP(
        _board(), pixels, cam.intrinsics.K, dist, rvec, tvec, True, cv2.SOLVEPNP_ITERATIVE
    )
    assert ok
    np.testing.assert_allclose(plane.rvec, rvec.ravel(), atol=1e-7)
    np.testing.assert_allclose(plane.tvec, tvec.ravel(), atol=1e-5)
    reproj, _ = cv2.projectPoints(_board(), rvec, tvec, cam.intrinsics.K, dist)
    rms_cv = np.sqrt(np.mean(np.sum((reproj.reshape(-1, 2) - pixels) ** 2, axis=1)))
    assert plane.rms_px == pytest.approx(rms_cv, rel=1e-6)


def test_pose_covariance_matches_monte_carlo() -> None:
    # The profile held; 300 noisy views of the board. The relative standard error of a
    # standard deviation from 300 samples is about 4 %.
    rng = np.random.default_rng(11)
    profile = sim.true_profile()
    poses, predicted = [], []
    for _ in range(300):
        pixels = sim.board_pixels() + rng.normal(0.0, 0.3, (len(_board()), 2))
        plane = estimate_plane(profile, _board(), pixels, thickness=sim.THICKNESS_MM)
        poses.append(np.concatenate([plane.rvec, plane.tvec]))
        predicted.append(plane.pose_sigma)
    ratio = np.median(predicted, axis=0) / np.std(poses, axis=0, ddof=1)
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio


def test_symmetric_targets_are_named() -> None:
    assert orientation_ambiguity(sim.TARGET) is None  # 9x6: the colours fix the half turn
    note = orientation_ambiguity(ChessboardTarget((8, 6), 25.0))
    assert note is not None and "180 deg" in note
    assert orientation_ambiguity(make_target("circles", "4x4", 10.0)) is not None
    assert orientation_ambiguity(make_target("acircles", "4x11", 10.0)) is None
    plane = estimate_plane(
        sim.true_profile(), _board(), sim.board_pixels(), target=ChessboardTarget((8, 6), 25.0)
    )
    assert plane.ambiguity == note


def test_json_round_trip() -> None:
    rng = np.random.default_rng(1)
    pixels = sim.board_pixels() + rng.normal(0.0, 0.3, (len(_board()), 2))
    plane = estimate_plane(sim.true_profile(), _board(), pixels, thickness=2.5)
    back = Plane.from_json(plane.to_json())
    for name in ("rvec", "tvec", "covariance", "object_points", "pixels"):
        np.testing.assert_array_equal(getattr(back, name), getattr(plane, name))
    assert (back.thickness, back.rms_px, back.image_size) == (2.5, plane.rms_px, plane.image_size)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("covariance", [[0.0] * 6] * 5, "covariance must have shape"),
        ("covariance", (-np.eye(6)).tolist(), "positive semi-definite"),
        ("covariance", (np.eye(6) + np.triu(np.ones((6, 6)), 1)).tolist(), "symmetric"),
        ("rvec", [0.0, float("nan"), 0.0], "rvec must be finite"),
        ("n_points", 3, "object_points must have shape"),
        ("n_points", 10**9, "n_points must be an integer"),
        ("image_size", [0, 480], "image_size width"),
        ("thickness", "3", "thickness must be a number"),
        ("ambiguity", 5, "ambiguity must be null"),
        ("format", "undistort-profile", "not an undistort plane"),
    ],
)
def test_from_dict_names_the_bad_field(field: str, value: object, message: str) -> None:
    data = estimate_plane(sim.true_profile(), _board(), sim.board_pixels()).to_dict()
    data[field] = value
    with pytest.raises(InvalidInputError, match=message):
        Plane.from_dict(json.loads(json.dumps(data)) if field != "rvec" else data)


def test_from_dict_names_a_missing_field() -> None:
    data = estimate_plane(sim.true_profile(), _board(), sim.board_pixels()).to_dict()
    del data["pixels"]
    with pytest.raises(InvalidInputError, match="missing 'pixels'"):
        Plane.from_dict(data)


def test_refuses_too_few_points() -> None:
    with pytest.raises(PlaneError, match="at least 6 points") as err:
        estimate_plane(sim.true_profile(), _board()[:5], sim.board_pixels()[:5])
    assert err.value.reason == "too_few_points"


def test_refuses_points_on_a_line() -> None:
    row = slice(0, sim.PATTERN[0])  # the board's first row of corners
    with pytest.raises(PlaneError, match="on a line") as err:
        estimate_plane(sim.true_profile(), _board()[row], sim.board_pixels()[row])
    assert err.value.reason == "degenerate"


def test_refuses_a_board_seen_in_a_few_pixels() -> None:
    obj = _board()
    pixels = 320.0 + 0.01 * obj[:, :2]  # a 2 px wide image of the board
    with pytest.raises(PlaneError, match="within a few pixels") as err:
        estimate_plane(sim.true_profile(), obj, pixels)
    assert err.value.reason == "degenerate"


def test_refuses_a_high_rms() -> None:
    # Corners 4 px off (a bad detection): the points do not fit one pose.
    rng = np.random.default_rng(2)
    pixels = sim.board_pixels() + rng.normal(0.0, 4.0, (len(_board()), 2))
    with pytest.raises(PlaneError, match=r"RMS is .* over the limit of 2 px") as err:
        estimate_plane(sim.true_profile(), _board(), pixels)
    assert err.value.reason == "rms_too_high"
    assert estimate_plane(sim.true_profile(), _board(), pixels, max_rms_px=10.0).rms_px > 2.0


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"thickness": -1.0}, InvalidParameterError, "thickness"),
        ({"thickness": float("nan")}, InvalidParameterError, "thickness"),
        ({"max_rms_px": 0.0}, InvalidParameterError, "max_rms_px"),
    ],
)
def test_refuses_bad_parameters(kwargs: dict, error: type, message: str) -> None:
    with pytest.raises(error, match=message):
        estimate_plane(sim.true_profile(), _board(), sim.board_pixels(), **kwargs)


def test_refuses_bad_arrays() -> None:
    with pytest.raises(ShapeError, match="54 object points but 53 pixels"):
        estimate_plane(sim.true_profile(), _board(), sim.board_pixels()[:-1])
    bad = sim.board_pixels().copy()
    bad[3, 0] = np.inf
    with pytest.raises(InvalidInputError, match="pixels must be finite"):
        estimate_plane(sim.true_profile(), _board(), bad)
    lifted = _board().copy()
    lifted[0, 2] = 1.0
    with pytest.raises(InvalidInputError, match="planar target"):
        estimate_plane(sim.true_profile(), lifted, sim.board_pixels())


def test_refit_with_another_profile_reports_the_change() -> None:
    rng = np.random.default_rng(4)
    pixels = sim.board_pixels() + rng.normal(0.0, 0.3, (len(_board()), 2))
    plane = estimate_plane(sim.true_profile(), _board(), pixels, thickness=sim.THICKNESS_MM)
    other = refit_plane(sim.calibrated(0.3, rng).to_profile(), plane)
    assert other.thickness == plane.thickness
    np.testing.assert_array_equal(other.pixels, plane.pixels)
    change = plane_change(plane, other)
    # the independent computation: the corners of the board's extent placed by each pose
    x0, y0, x1, y1 = plane.extent
    corners = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], dtype=float)
    moved = [
        np.linalg.norm(
            cv2.Rodrigues(other.rvec)[0] @ c
            + other.tvec
            - cv2.Rodrigues(plane.rvec)[0] @ c
            - plane.tvec
        )
        for c in corners
    ]
    np.testing.assert_allclose(change["distance_mm"], moved, rtol=1e-12)
    assert 0.0 < change["max_mm"] < 5.0
    assert plane_change(plane, plane)["max_mm"] == 0.0


def _detected_order(target: ChessboardTarget, turn_deg: float) -> str:
    """How the detector numbers the target's corners in a rendered view turned in its plane."""
    cam = sim.camera()
    obj = target.object_points()
    R = (
        cv2.Rodrigues(np.array([0.3, -0.2, 0.0]))[0]
        @ cv2.Rodrigues(np.array([0.0, 0.0, np.radians(turn_deg)]))[0]
    )
    t = np.array([0.0, 0.0, 420.0]) - R @ ((obj.min(axis=0) + obj.max(axis=0)) / 2.0)
    rvec = cv2.Rodrigues(R)[0].ravel()
    view = VirtualCamera(cam.intrinsics, cam.model, rvec[None], t[None], obj, cam.image_size)
    detection = target.detect(render_targets(view, target, supersample=1)[0])
    assert detection.ok and detection.corners is not None
    exact = project_points(obj, rvec, t, cam.intrinsics, cam.model)
    if np.abs(detection.corners - exact).max() < 2.0:
        return "as drawn"
    assert np.abs(detection.corners[::-1] - exact).max() < 2.0
    return "turned"


def test_the_detector_order_is_ambiguous_where_turns_say() -> None:
    # The evidence for ChessboardTarget.turns: OpenCV's detector on rendered boards turned
    # by quarter turns in their plane. 9x6 is numbered one way whatever the view (the
    # colours tell); 8x6 (a half turn keeps the colours) either way, depending on the view.
    asymmetric = {_detected_order(ChessboardTarget((9, 6), 25.0), a) for a in (0, 90, 180, 270)}
    symmetric = {_detected_order(ChessboardTarget((8, 6), 25.0), a) for a in (0, 90, 180, 270)}
    assert len(asymmetric) == 1
    assert symmetric == {"as drawn", "turned"}
