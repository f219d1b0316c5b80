"""calib.profiles.approximate: the closest OpenCV lens to one OpenCV cannot express, and its deviation.

Reference: cv2.projectPoints with the fitted (k1, k2, p1, p2, k3) images the
same undistorted rays; its distance from the original lens's raw pixels is the
deviation the approximation states (measured here on other, random pixels).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.errors import InvalidInputError
from calib.models import make_model
from calib.profiles import Profile, from_opencv_yaml, to_opencv_yaml
from calib.profiles.approximate import MAX_DEVIATION_PX, approximate_opencv
from tests.support.lenses import HD, HD_SIZE, sample_model

#: A gentle piecewise lens (the kind a narrow-angle camera fits), close to polynomial.
GENTLE = make_model("piecewise", {"f1": 0.995, "d1": -0.01, "f2": 0.985}, r2=1.2)


def _opencv_deviation(profile: Profile, approx: Profile, n: int = 4000) -> float:
    """Largest distance between the original raw pixels and cv2.projectPoints of their rays."""
    rng = np.random.default_rng(7)
    w, h = profile.image_size
    raw = rng.uniform([-0.5, -0.5], [w - 0.5, h - 0.5], (n, 2))
    xy, ok = profile.model.undistort(profile.intrinsics.normalized_from_pixels(raw))
    xy, raw = xy[ok], raw[ok]
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    coeffs = approx.model.opencv_coefficients()
    assert coeffs is not None
    projected, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), approx.intrinsics.K, coeffs)
    return float(np.linalg.norm(projected.reshape(-1, 2) - raw, axis=1).max())


def test_states_the_deviation_opencv_itself_shows() -> None:
    profile = Profile(HD, GENTLE, HD_SIZE, {"rms": 0.2})
    approx = approximate_opencv(profile, max_deviation_px=1.0)
    assert approx.profile.model.id == "opencv5" and approx.points > 1000
    measured = _opencv_deviation(profile, approx.profile)
    # the stated maximum is over a 64-column grid; random pixels between its nodes
    # may exceed it a little, never by much
    assert measured <= 1.1 * approx.max_deviation_px + 1e-3
    assert measured >= 0.5 * approx.max_deviation_px
    assert approx.profile.quality["approximated_from"] == "piecewise"
    assert approx.profile.quality["rms"] == 0.2
    # and it is exportable now
    assert from_opencv_yaml(to_opencv_yaml(approx.profile)).model.id == "opencv5"


def test_refuses_above_the_limit_with_the_numbers() -> None:
    profile = Profile(HD, sample_model("piecewise"), HD_SIZE)  # a strong barrel lens
    with pytest.raises(InvalidInputError, match=r"deviates up to .* px .* limit of 0.05 px"):
        approximate_opencv(profile)
    assert MAX_DEVIATION_PX == 0.05


def test_an_opencv_lens_is_returned_unchanged() -> None:
    profile = Profile(HD, sample_model("opencv5"), HD_SIZE)
    approx = approximate_opencv(profile)
    assert approx.profile is profile and approx.max_deviation_px == 0.0


@pytest.mark.parametrize("limit", [0.0, -1.0, float("nan")])
def test_rejects_a_bad_limit(limit: float) -> None:
    with pytest.raises(InvalidInputError, match="positive"):
        approximate_opencv(Profile(HD, GENTLE, HD_SIZE), limit)
