"""The report of a wide-angle (angular) profile: h(theta), the field in degrees, residuals
against theta; radial profiles keep f(r).

References: the corner's angle is the smallest positive root of the fitted OpenCV fisheye
polynomial theta (1 + k1 theta^2 + ... + k4 theta^8) = r_d (numpy.roots, independent of
the lens model's Newton inverse); the data's largest angle is that of the simulated board
points in the camera frame (the simulator's poses, not the fit); a valid angle is where a
dense sampling of theta h(theta) stops increasing.
"""

from __future__ import annotations

import math
import re
from functools import cache

import cv2
import numpy as np

from calib.calibration import CalibrationResult, calibrate
from calib.camera import Intrinsics
from calib.maps.region import image_corners
from calib.models import AngularModel, make_model
from calib.profiles import Profile
from calib.report import Report, make_report
from calib.report.context import make_context
from calib.report.lens_figure import angle_function, angular_markers
from calib.simulate import VirtualCamera, chessboard_camera
from calib.targets import View

#: OpenCV's fisheye model as the truth: a 640x480 camera whose corners are about 90
#: degrees off axis, the boards reaching about 60.
TRUTH = make_model("kannala-brandt", [-0.02, 0.003, 0.0, 0.0])


@cache
def _wide() -> tuple[VirtualCamera, list[View], CalibrationResult, Report]:
    cam = chessboard_camera(
        TRUTH, (9, 6), 1.0, image_size=(640, 480), focal=260.0, views=4, fill=0.7
    )
    views = cam.views(0.1, np.random.default_rng(3))
    result = calibrate(views, cam.image_size, "kannala-brandt")
    assert isinstance(result, CalibrationResult)
    report = make_report(result.to_profile(), result=result, views=views, truth=cam)
    return cam, views, result, report


def _decode(png: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    assert image is not None
    return image


def _degrees(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"(\d+(?:\.\d+)?)°", text)]


def test_angular_report_draws_h_of_theta_and_the_residuals_against_theta() -> None:
    _, _, _, report = _wide()
    keys = [f.key for f in report.figures]
    assert keys[:2] == ["angular", "lines"] and "radial" not in keys
    assert {"residual_stats", "coverage"} <= set(keys)
    for fig in report.figures:
        assert float(np.std(_decode(fig.png)[..., :3])) > 5.0, fig.key
    first = report.figures[0]
    assert first.title == "1. Angular distortion h(θ)" and "r_d = θ·h(θ)" in first.caption
    stats = next(f for f in report.figures if f.key == "residual_stats")
    assert "angle of the corner's ray from the optical axis" in stats.caption


def test_summary_says_the_projection_and_the_field_in_degrees() -> None:
    cam, views, result, report = _wide()
    rows = dict(report.summary)
    assert rows["projection"].startswith("angular")
    assert "valid radius" not in rows
    # the farthest corner's angle: a root of the fitted fisheye polynomial (numpy.roots)
    K = result.intrinsics
    rd = np.hypot(*K.normalized_from_pixels(image_corners(cam.image_size)).T).max()
    k1, k2, k3, k4 = result.model.vector
    roots = np.roots([k4, 0, k3, 0, k2, 0, k1, 0, 1, -rd])
    theta = min(r.real for r in roots if abs(r.imag) < 1e-9 and r.real > 0)
    assert math.degrees(theta) > 85.0  # a wide field indeed
    assert _degrees(rows["field"]) == [round(math.degrees(theta), 1)]
    # the data's largest angle: the simulated board points in the camera frame
    true_angles = []
    for rvec, tvec in zip(cam.rvecs, cam.tvecs, strict=True):
        X = cam.object_points @ cv2.Rodrigues(rvec)[0].T + tvec
        true_angles.append(np.arctan2(np.hypot(X[:, 0], X[:, 1]), X[:, 2]).max())
    assert len(true_angles) == len(views)
    reach = _degrees(rows["data reach"])[0]
    assert abs(reach - math.degrees(max(true_angles))) < 0.3
    # the boards reach about two thirds of the field: the report says the edge is extrapolated
    assert any("outer field is extrapolated" in w for w in report.warnings)


def test_piecewise_theta_marks_its_knots_the_data_and_a_valid_angle_inside_the_image() -> None:
    K = Intrinsics(200.0, 0.0, 200.0, 319.5, 239.5)
    lens = make_model(
        "piecewise-theta", {"f1": 0.99, "d1": -0.05, "f2": 0.9, "f3": 0.6}, theta2=1.5
    )
    assert isinstance(lens, AngularModel)
    profile = Profile(K, lens, (640, 480), {"fit": "piecewise-theta-3"})
    # the valid angle, independently: where a dense sampling of theta h(theta) turns over
    theta = np.linspace(0.0, math.pi, 200001)
    rd = lens.distorted_radius(theta)
    fold = theta[np.argmax(np.diff(rd) <= 0)]
    assert abs(lens.valid_angle() - fold) < 1e-4
    ctx = make_context(profile, None, None, None, "", None)
    assert ctx.angular and not ctx.corners_in_field  # the corners are past the fold
    markers = {label: value for value, label, _, _ in angular_markers(ctx)}
    assert markers["θ1"] == 0.5 and markers["θ2"] == 1.0 and markers["θ3 = θ2"] == 1.5
    assert abs(markers["valid angle"] - fold) < 1e-4
    report = make_report(profile)
    assert [f.key for f in report.figures] == ["angular", "lines"]
    assert any(f"θ = {math.degrees(fold):.1f}°" in w for w in report.warnings)
    assert dict(report.summary)["valid angle"] == f"{math.degrees(fold):.1f}°, inside the image"


def test_h_of_theta_of_a_perspective_lens_ends_before_90_degrees() -> None:
    lens = make_model("r2r4", {"k1": -0.1, "k2": 0.01})
    theta = np.radians([0.0, 20.0, 45.0, 89.0, 90.0, 120.0])
    h = angle_function(lens, theta)
    r = np.tan(theta[1:4])
    np.testing.assert_allclose(h[1:4], r * (1 - 0.1 * r**2 + 0.01 * r**4) / theta[1:4], rtol=1e-12)
    assert h[0] == 1.0 and np.isnan(h[4:]).all()


def test_a_radial_profile_keeps_f_of_r_and_no_field_in_degrees() -> None:
    lens = make_model("r2r4", {"k1": -0.2, "k2": 0.05})
    report = make_report(Profile(Intrinsics(500, 0, 500, 319.5, 239.5), lens, (640, 480)))
    assert [f.key for f in report.figures] == ["radial", "lines"]
    rows = dict(report.summary)
    assert "projection" not in rows and "valid radius" in rows
