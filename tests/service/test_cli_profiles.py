"""Profiles on the command line: JSON, OpenCV YAML and ROS YAML read wherever a profile is
taken, ``undistort export``, and ``--approximate`` for lenses the YAML formats cannot express
(and for a kannala-brandt lens written as JSON: piecewise-theta, with a closed-form inverse).

References: cv2.FileStorage reads the OpenCV file; the YAML profile gives the same
remap tables as the JSON one (calib.maps.build_maps); an approximation's stated
deviation is compared with calib.profiles.approximate's own figure for the same profile.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib import Intrinsics
from calib.maps import build_maps
from calib.models import make_model
from calib.profiles import Profile, load_profile
from calib.profiles.approximate import approximate_closed_form, approximate_opencv
from service.cli import main
from tests.support import boards
from tests.support.lenses import HD, HD_SIZE, sample_model

R2R4 = make_model("r2r4", {"k1": -0.25, "k2": 0.08})


@pytest.fixture
def r2r4_json(tmp_path: Path) -> Path:
    path = tmp_path / "cam.json"
    Profile(HD, R2R4, HD_SIZE, {"rms": 0.21}).save(path)
    return path


def test_export_to_opencv_yaml_is_read_by_opencv(tmp_path: Path, r2r4_json: Path) -> None:
    out = tmp_path / "cam.yaml"
    assert main(["export", str(r2r4_json), str(out)]) == 0
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("camera_matrix").mat(), HD.K)
    np.testing.assert_allclose(
        fs.getNode("distortion_coefficients").mat().ravel(), [-0.25, 0.08, 0, 0, 0]
    )
    assert fs.getNode("avg_reprojection_error").real() == 0.21
    fs.release()


@pytest.mark.parametrize("name", ["cam.yaml", "cam.ros.yaml"])
def test_maps_from_a_yaml_profile_equal_the_json_ones(
    tmp_path: Path, r2r4_json: Path, name: str
) -> None:
    yaml_profile = tmp_path / name
    assert main(["export", str(r2r4_json), str(yaml_profile)]) == 0
    assert load_profile(yaml_profile).model.to_dict() == R2R4.to_dict()
    for src, npz in ((r2r4_json, "a.npz"), (yaml_profile, "b.npz")):
        assert main(["maps", str(src), "--size", "640x360", "--out", str(tmp_path / npz)]) == 0
    with np.load(tmp_path / "a.npz") as a, np.load(tmp_path / "b.npz") as b:
        np.testing.assert_array_equal(a["map1"], b["map1"])
        np.testing.assert_array_equal(a["camera_matrix"], b["camera_matrix"])


def test_ros_yaml_round_trip_through_export(tmp_path: Path, r2r4_json: Path) -> None:
    ros, back = tmp_path / "cam.ros.yaml", tmp_path / "back.json"
    assert main(["export", str(r2r4_json), str(ros)]) == 0
    assert "distortion_model: plumb_bob" in ros.read_text()
    assert main(["export", str(ros), str(back)]) == 0
    again = Profile.load(back)
    assert again.model.to_dict() == R2R4.to_dict() and again.intrinsics == HD


def test_piecewise_to_yaml_is_refused_without_approximate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "pw.json"
    Profile(HD, sample_model("piecewise"), HD_SIZE).save(src)
    out = tmp_path / "pw.yaml"
    assert main(["export", str(src), str(out)]) == 2
    err = capsys.readouterr().err
    assert "cannot be written as OpenCV YAML" in err
    assert "--approximate" in err and "--max-deviation, 0.05 px" in err  # the way out, named
    assert not out.exists()
    # with --approximate at the default limit (0.05 px) this strong lens is still refused
    assert main(["export", str(src), str(out), "--approximate"]) == 2
    err = capsys.readouterr().err
    assert "limit of 0.05 px" in err and "refused" in err
    assert not out.exists()


def test_approximate_writes_the_closest_opencv_lens_and_says_how_close(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    profile = Profile(HD, sample_model("piecewise"), HD_SIZE)
    src, out = tmp_path / "pw.json", tmp_path / "pw.ros.yaml"
    profile.save(src)
    argv = ["export", str(src), str(out), "--approximate", "--max-deviation", "20"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    expected = approximate_opencv(profile, 20.0)
    assert f"largest deviation {expected.max_deviation_px:.3g} px" in err
    written = load_profile(out)
    assert written.model.id == "opencv5"
    np.testing.assert_allclose(written.model.vector, expected.profile.model.vector)
    # the tables of the written file are the approximation's
    t = build_maps(written.intrinsics, written.model, (320, 180))
    assert np.isfinite(t.map1).all()


def test_a_yaml_profile_that_is_not_one_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\ncamera_matrix: 3\n")
    assert main(["maps", str(bad), "--out", str(tmp_path / "m.npz")]) == 2
    assert "distortion_coefficients" in capsys.readouterr().err


def test_the_commands_read_profiles_through_the_same_check(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``undistort export`` (every command's profile file) refuses what PUT refuses."""
    doc = boards.fitted_profile().to_dict()
    doc["intrinsics"]["gamma"] = 1e308
    bad = tmp_path / "skewed.json"
    bad.write_text(json.dumps(doc))
    assert main(["export", str(bad), str(tmp_path / "out.yaml")]) == 2
    assert "skew" in capsys.readouterr().err
    assert not (tmp_path / "out.yaml").exists()


# -- wide-angle lenses: OpenCV fisheye YAML, ROS equidistant, piecewise-theta <-> kannala-brandt --

#: A wide lens (OpenCV's fisheye model, the corners about 110 degrees off axis).
WIDE = Profile(
    Intrinsics(250.0, 0.0, 250.0, 319.5, 319.5),
    make_model("kannala-brandt", [-0.0131, 0.0018, -0.0009, 0.0001]),
    (640, 640),
)


def test_fisheye_export_is_opencv_fisheye_and_comes_back_exactly(tmp_path: Path) -> None:
    src, out, ros = tmp_path / "kb.json", tmp_path / "kb.yaml", tmp_path / "kb.ros.yaml"
    WIDE.save(src)
    assert main(["export", str(src), str(out)]) == 0
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)  # OpenCV reads the file
    assert fs.getNode("fisheye_model").real() == 1
    D = fs.getNode("distortion_coefficients").mat().ravel()
    fs.release()
    assert D.tolist() == WIDE.model.vector.tolist()
    assert main(["export", str(out), str(ros)]) == 0
    again = load_profile(ros)
    assert again.model.to_dict() == WIDE.model.to_dict() and again.intrinsics == WIDE.intrinsics


def test_a_fisheye_yaml_with_five_coefficients_is_exit_2_naming_the_count(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.yaml"
    fs = cv2.FileStorage(str(bad), cv2.FILE_STORAGE_WRITE)
    for key in ("image_width", "image_height"):
        fs.write(key, 640)
    fs.write("fisheye_model", 1)
    fs.write("camera_matrix", WIDE.intrinsics.K)
    fs.write("distortion_coefficients", np.array([[-0.01, 0.001, 0.0, 0.0, 0.0]]))
    fs.release()
    assert main(["export", str(bad), str(tmp_path / "out.json")]) == 2
    err = capsys.readouterr().err
    assert "4 distortion coefficients (k1, k2, k3, k4), got 5" in err
    assert not (tmp_path / "out.json").exists()


def test_approximate_gives_kannala_brandt_a_closed_form_inverse_and_back(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src, closed, yml = tmp_path / "kb.json", tmp_path / "pt.json", tmp_path / "pt.yaml"
    WIDE.save(src)
    assert main(["export", str(src), str(closed), "--approximate"]) == 0
    err = capsys.readouterr().err
    expected = approximate_closed_form(WIDE)
    assert f"approximated by {expected.by}: largest deviation" in err
    assert f"{expected.max_deviation_px:.3g} px" in err
    written = load_profile(closed)
    assert written.model.id == "piecewise-theta" and written.model.closed_form_inverse
    np.testing.assert_allclose(written.model.vector, expected.profile.model.vector)
    # piecewise-theta to fisheye YAML: refused naming --approximate, else kannala-brandt
    assert main(["export", str(closed), str(yml)]) == 2
    assert "--approximate" in capsys.readouterr().err and not yml.exists()
    assert main(["export", str(closed), str(yml), "--approximate"]) == 0
    err = capsys.readouterr().err
    assert "approximated by OpenCV's fisheye (k1, k2, k3, k4): largest deviation" in err
    assert load_profile(yml).model.id == "kannala-brandt"


def test_the_report_of_a_fisheye_yaml_draws_h_of_theta(tmp_path: Path) -> None:
    """``undistort report`` on OpenCV fisheye YAML: figure 1 is h(theta), the field in degrees."""
    src, yml, page = tmp_path / "kb.json", tmp_path / "kb.yaml", tmp_path / "report.html"
    WIDE.save(src)
    assert main(["export", str(src), str(yml)]) == 0
    assert main(["report", str(yml), "-o", str(page)]) == 0
    html = page.read_text()
    assert "1. Angular distortion h(θ)" in html and "Radial distortion f(r)" not in html
    assert "from the axis" in html and "°" in html
