"""The drift check's model rule (calib.checks.drift) on real images and on the simulator.

Real data (OpenCV's sample stereo pair, ../shared/data/opencv-left): the left camera's
profile must pass its own images and fail the right camera's images and a profile
whose d1 is scaled by 0.7; a profile from one half of the left set (the even images)
must pass the other half. Simulator (calib.simulate): a camera calibrated from noisy
views, then checked with fresh noisy views of known changes; the expected verdicts are
the changes' (an unchanged camera passes, a changed one fails), the magnitudes those
docs/trust.md states as found.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.calibration.calibrate import calibrate
from calib.camera import Intrinsics
from calib.checks.verify import verify
from calib.models import make_model
from calib.profiles import Profile
from calib.simulate import VirtualCamera, chessboard_camera
from calib.targets import ChessboardTarget, load_image, views_from_detections

LENS = make_model("r2r4", {"k1": -0.3, "k2": 0.1})
CAMERA = chessboard_camera(LENS, views=5)
NOISE = 0.3


@pytest.fixture(scope="module")
def opencv(shared_data):  # type: ignore[no-untyped-def]
    board = ChessboardTarget((9, 6), 1.0)
    views = {}
    for side in ("left", "right"):
        paths = sorted((shared_data / "opencv-left").glob(f"{side}*.jpg"))
        views[side] = views_from_detections(
            [board.detect(load_image(p), p.name) for p in paths], board
        )[0]
    left = calibrate(views["left"], (640, 480), "piecewise").to_profile()  # type: ignore[union-attr]
    return views, left


@pytest.mark.realdata
def test_left_profile_passes_left_images_and_fails_a_swapped_camera(opencv) -> None:  # type: ignore[no-untyped-def]
    views, left = opencv
    same = verify(left, views["left"])
    assert same.rule == "model" and same.verdict == "pass", same.reason
    assert same.drift is not None and same.drift.statistic < 1.2
    # the change the same images ask for is nothing, within its uncertainty
    assert same.drift.change_px["max"] < same.drift.change_px["sigma_at_max"]
    swapped = verify(left, views["right"])
    assert swapped.verdict == "fail" and swapped.drift.p_value < 1e-6, swapped.reason
    assert any(r["disagrees"] for r in swapped.drift.regions)
    # the old fixed threshold passes the swapped camera (the complaint) and stays
    # available as an option
    fixed = verify(left, views["right"], max_rms_px=0.5)
    assert fixed.rule == "max_rms" and fixed.verdict == "pass" and fixed.max_rms_px == 0.5


@pytest.mark.realdata
def test_perturbed_profile_fails_and_a_half_set_profile_passes(opencv) -> None:  # type: ignore[no-untyped-def]
    views, left = opencv
    params = dict(left.model.params)
    params["d1"] *= 0.7
    model = left.model.with_params([params[k] for k in left.model.param_names])
    bad = verify(dataclasses.replace(left, model=model), views["left"])
    assert bad.verdict == "fail", bad.reason
    assert bad.drift.change_px["max"] > 3 * bad.drift.change_px["sigma_at_max"]
    even, odd = views["left"][0::2], views["left"][1::2]
    half = calibrate(even, (640, 480), "piecewise").to_profile()  # type: ignore[union-attr]
    assert half.covariance is not None and half.covariance.dof is not None
    check = verify(half, odd)
    assert check.verdict == "pass", check.reason
    one = verify(half, odd[:1])  # one board cannot tell a refocus from a moved board
    assert one.verdict == "inconclusive", one.reason


def _drifted(lens=LENS, **changes: float) -> VirtualCamera:  # type: ignore[no-untyped-def]
    K = Intrinsics(**{**CAMERA.intrinsics.to_dict(), **changes})
    return VirtualCamera(
        K, lens, CAMERA.rvecs, CAMERA.tvecs, CAMERA.object_points, CAMERA.image_size
    )


@pytest.fixture(scope="module")
def simulated() -> Profile:
    views = CAMERA.views(NOISE, np.random.default_rng(5))
    return calibrate(views, CAMERA.image_size, "r2r4").to_profile()  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ("changes", "lens"),
    [
        ({}, LENS),
        ({"alpha": 560.0 * 1.1, "beta": 560.0 * 1.1}, LENS),
        ({}, make_model("r2r4", {"k1": -0.24, "k2": 0.1})),
        ({"u0": 319.5 + 80.0}, LENS),
    ],
    ids=["unchanged", "focus-10-percent", "lens-swap-k1-20-percent", "principal-point-80px"],
)
def test_simulated_changes_are_found(simulated: Profile, changes: dict[str, float], lens) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(11)
    result = verify(simulated, _drifted(lens, **changes).views(NOISE, rng))
    expected = "pass" if not changes and lens is LENS else "fail"
    assert result.verdict == expected, result.reason
    assert result.rule == "model" and result.drift is not None
