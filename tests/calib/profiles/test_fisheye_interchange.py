"""Wide-angle profiles in OpenCV fisheye YAML and ROS ``equidistant`` camera_info, the
import check in the angle from the axis, and the approximations between the angular models.

References: ``cv2.FileStorage`` reads what we write; ``cv2.fisheye.projectPoints`` (OpenCV's
own fisheye model, skew as its separate ``alpha``) images rays where our ``kannala-brandt``
profile read back from that file does; PyYAML parses the ROS layout; an approximation's
stated deviation is compared with ``cv2.fisheye.projectPoints`` of the fitted coefficients
on other, random pixels.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import yaml

from calib import Intrinsics, make_model
from calib.errors import InvalidInputError
from calib.profiles import (
    Profile,
    detect_format,
    from_opencv_yaml,
    from_ros_yaml,
    read_profile,
    to_opencv_yaml,
    to_ros_yaml,
)
from calib.profiles.approximate import (
    approximate_closed_form,
    approximate_fisheye,
    approximation_for,
)
from calib.profiles.plausible import lens_problem
from tests.support.lenses import HD, HD_SIZE, sample_model

#: A 2.8 mm class lens on a 640x640 sensor: the image corners about 110 degrees off axis.
WIDE_K = Intrinsics(alpha=250.0, gamma=0.3, beta=250.5, u0=320.25, v0=318.75)
WIDE_SIZE = (640, 640)
#: OpenCV fisheye coefficients with every digit significant (an exact round trip shows).
WIDE_D = [-0.013123456789012345, 0.0018765432109876543, -0.00091234567890123, 0.000101234567]
WIDE = Profile(WIDE_K, make_model("kannala-brandt", WIDE_D), WIDE_SIZE, {"rms": 0.27})


def _fisheye_yaml(coeffs: list[float]) -> str:
    """A FileStorage fisheye document as OpenCV's camera_calibration sample writes it."""
    fs = cv2.FileStorage(
        ".yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | cv2.FILE_STORAGE_FORMAT_YAML
    )
    fs.write("image_width", 640)
    fs.write("image_height", 640)
    fs.write("fisheye_model", 1)
    fs.write("camera_matrix", WIDE_K.K)
    fs.write("distortion_coefficients", np.asarray(coeffs, dtype=np.float64).reshape(-1, 1))
    return str(fs.releaseAndGetString())


def test_fisheye_yaml_is_opencv_fisheye_and_round_trips_exactly() -> None:
    text = to_opencv_yaml(WIDE)
    fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    K, D = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    assert fs.getNode("fisheye_model").real() == 1
    assert fs.getNode("distortion_model").string() == "fisheye"
    fs.release()
    assert D.shape == (4, 1)  # as cv2.fisheye.calibrate returns D
    # OpenCV's fisheye projection with the file's K and D images rays where our lens does
    rng = np.random.default_rng(3)
    theta = rng.uniform(0, math.radians(85), 500)  # projectPoints takes points in front
    phi = rng.uniform(-math.pi, math.pi, 500)
    rays = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    cv_px, _ = cv2.fisheye.projectPoints(
        rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D, alpha=K[0, 1] / K[0, 0]
    )
    back = from_opencv_yaml(text)
    xy_d, ok = back.model.distort_rays(rays)
    assert ok.all()
    ours = back.intrinsics.pixels_from_normalized(xy_d)
    np.testing.assert_allclose(ours, cv_px.reshape(-1, 2), atol=1e-9)
    # exact: every digit of K and D comes back
    assert back.model.to_dict() == WIDE.model.to_dict() and back.intrinsics == WIDE_K
    assert back.quality == {"rms": 0.27}
    assert detect_format(text) == "opencv-yaml"  # distortion_model does not make it ROS


def test_ros_equidistant_round_trips_exactly() -> None:
    text = to_ros_yaml(WIDE, camera_name="wide")
    doc = yaml.safe_load(text)
    assert doc["distortion_model"] == "equidistant"
    assert doc["distortion_coefficients"] == {"rows": 1, "cols": 4, "data": WIDE_D}
    assert detect_format(text) == "ros-yaml"
    back = from_ros_yaml(text)
    assert back.model.to_dict() == WIDE.model.to_dict() and back.intrinsics == WIDE_K


def test_opencv_sample_fisheye_file_is_read() -> None:
    """``fisheye_model: 1`` alone (OpenCV's camera_calibration sample) names the model."""
    profile = read_profile(_fisheye_yaml(WIDE_D), "opencv-yaml")
    assert profile.model.id == "kannala-brandt" and profile.model.vector.tolist() == WIDE_D


@pytest.mark.parametrize("count", [3, 5, 8])
def test_a_fisheye_vector_of_another_length_is_refused_naming_it(count: int) -> None:
    coeffs = [0.01, 0.001, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:count]
    with pytest.raises(InvalidInputError, match=rf"4 distortion coefficients .*got {count}"):
        from_opencv_yaml(_fisheye_yaml(coeffs))
    doc = yaml.safe_load(to_ros_yaml(WIDE))
    doc["distortion_coefficients"] = {"rows": 1, "cols": count, "data": coeffs}
    with pytest.raises(InvalidInputError, match=rf"4 distortion coefficients .*got {count}"):
        from_ros_yaml(yaml.safe_dump(doc))


def test_disagreeing_model_names_are_refused() -> None:
    text = _fisheye_yaml(WIDE_D).replace(
        "fisheye_model: 1", "fisheye_model: 1\ndistortion_model: plumb_bob"
    )
    with pytest.raises(InvalidInputError, match="disagree"):
        from_opencv_yaml(text)
    with pytest.raises(InvalidInputError, match="'fov' is not supported"):
        from_opencv_yaml(
            text.replace("fisheye_model: 1\ndistortion_model: plumb_bob", "distortion_model: fov")
        )


def test_import_check_judges_an_angular_lens_in_theta() -> None:
    """The corners of an equidistant lens (r_d = theta) are at theta = their distorted radius."""
    K = Intrinsics(200.0, 0.0, 200.0, 499.5, 499.5)
    corner = math.hypot(500.0, 500.0) / 200.0  # distorted radius of the corner pixel edge
    assert math.degrees(corner) > 180 * 1.1  # beyond 90 degrees (and past a half sphere)
    equidistant = Profile(K, make_model("kannala-brandt"), (1000, 1000))
    assert lens_problem(equidistant) is None
    # the same camera with a lens that folds 60 degrees off axis is refused, in degrees
    folding = Profile(K, make_model("kannala-brandt", [-0.3, 0, 0, 0]), (1000, 1000))
    problem = lens_problem(folding)
    assert problem is not None and "up to 60.4 degrees from the axis" in problem
    # a wide piecewise-theta lens (beyond 90 degrees at the corners) passes too
    pt = approximate_closed_form(WIDE).profile
    assert pt.model.options["theta2"] > math.radians(100) and lens_problem(pt) is None


def test_piecewise_theta_is_refused_in_yaml_unless_approximated() -> None:
    pt = approximate_closed_form(WIDE).profile
    for export in (to_opencv_yaml, to_ros_yaml):
        with pytest.raises(InvalidInputError, match=r"piecewise-theta.*cannot be written.*kannala"):
            export(pt)
    approx = approximation_for(pt, "opencv-yaml")
    assert approx is not None and approx.profile.model.id == "kannala-brandt"
    assert from_opencv_yaml(to_opencv_yaml(approx.profile)).model.id == "kannala-brandt"


def _cv_fisheye_deviation(source: Profile, approx: Profile, n: int = 4000) -> float:
    """Largest distance between random raw pixels and cv2.fisheye.projectPoints of their rays."""
    rng = np.random.default_rng(11)
    w, h = source.image_size
    raw = rng.uniform([-0.5, -0.5], [w - 0.5, h - 0.5], (n, 2))
    rays, ok = source.model.undistort_rays(source.intrinsics.normalized_from_pixels(raw))
    ok &= rays[:, 2] > 0.05  # projectPoints divides by z: rays within ~87 degrees
    K = approx.intrinsics.K
    D = approx.model.fisheye_coefficients()
    assert D is not None
    projected, _ = cv2.fisheye.projectPoints(
        rays[ok].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D, alpha=K[0, 1] / K[0, 0]
    )
    return float(np.linalg.norm(projected.reshape(-1, 2) - raw[ok], axis=1).max())


def test_kannala_brandt_and_piecewise_theta_approximate_each_other() -> None:
    """KB -> piecewise-theta (closed-form inverse) within 0.05 px, and back, as OpenCV shows."""
    closed = approximate_closed_form(WIDE)
    assert closed.profile.model.id == "piecewise-theta" and closed.points > 3000
    assert 0 < closed.max_deviation_px <= 0.05
    assert closed.profile.quality["approximated_from"] == "kannala-brandt"
    assert approximation_for(WIDE, "json") is not None  # the JSON rule under --approximate
    assert approximation_for(WIDE, "opencv-yaml") is None  # fisheye YAML holds it as it is
    # the rays of random pixels through the piecewise lens land where the original's do
    rng = np.random.default_rng(5)
    raw = rng.uniform([-0.5, -0.5], [639.5, 639.5], (4000, 2))
    xy = WIDE_K.normalized_from_pixels(raw)
    rays_kb, ok_kb = WIDE.model.undistort_rays(xy)
    x_d, ok = closed.profile.model.distort_rays(rays_kb)
    assert ok_kb.all() and ok.all()
    between = np.linalg.norm(WIDE_K.pixels_from_normalized(x_d) - raw, axis=1).max()
    assert between <= 1.2 * closed.max_deviation_px + 1e-3
    # back to OpenCV's fisheye vector: the deviation stated is what cv2.fisheye shows
    back = approximate_fisheye(closed.profile, max_deviation_px=0.1)
    measured = _cv_fisheye_deviation(closed.profile, back.profile)
    assert measured <= 1.2 * back.max_deviation_px + 1e-3
    assert measured >= 0.3 * back.max_deviation_px


def test_a_lens_kannala_brandt_cannot_follow_is_refused_with_the_numbers() -> None:
    strong = Profile(HD, sample_model("piecewise-theta"), HD_SIZE)  # a kink KB cannot follow
    with pytest.raises(InvalidInputError, match=r"fisheye .* deviates up to .* limit of 0.05 px"):
        approximate_fisheye(strong)
