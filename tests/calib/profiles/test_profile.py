"""The profile document: JSON round trip, malformed documents, OpenCV/ROS YAML."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib import Intrinsics, make_model
from calib.errors import InvalidInputError, InvalidParameterError, UnknownModelError
from calib.profiles import (
    CoveredField,
    Profile,
    from_opencv_yaml,
    from_ros_yaml,
    to_opencv_yaml,
    to_ros_yaml,
)
from tests.support.lenses import (
    HD,
    HD_SIZE,
    SAMPLES,
    covered_profile,
    field_angles,
    inside_hull,
    sample_model,
    sentence_angles,
)


@pytest.mark.parametrize("model_id", sorted(SAMPLES))
def test_json_roundtrip_keeps_everything(model_id: str, tmp_path: Path) -> None:
    profile = Profile(HD, sample_model(model_id), HD_SIZE, {"rms": 0.21, "N": 1280})
    path = tmp_path / "profile.json"
    profile.save(path)
    again = Profile.load(path)
    assert again.to_dict() == profile.to_dict()
    assert json.loads(path.read_text())["model"] == model_id


@pytest.mark.parametrize(
    ("mutate", "error", "match"),
    [
        (lambda d: d.pop("intrinsics"), InvalidInputError, "intrinsics"),
        (lambda d: d.update(image_size=[640]), InvalidInputError, "image_size"),
        (lambda d: d.update(image_size=[640.5, 480]), InvalidInputError, "image_size"),
        (lambda d: d.update(format="something-else"), InvalidInputError, "format"),
        (lambda d: d.update(format_version=99), InvalidInputError, "format_version"),
        (lambda d: d.update(model="fisheye"), UnknownModelError, "fisheye"),
        (lambda d: d["params"].pop("k2"), InvalidParameterError, "k2"),
        (lambda d: d["intrinsics"].update(alpha=-1.0), InvalidParameterError, "focal"),
    ],
)
def test_rejects_malformed_documents(mutate, error, match) -> None:  # type: ignore[no-untyped-def]
    data = Profile(HD, sample_model("r2r4"), HD_SIZE).to_dict()
    mutate(data)
    with pytest.raises(error, match=match):
        Profile.from_dict(data)


def test_rejects_non_json_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match="JSON"):
        Profile.from_json("{not json")
    with pytest.raises(InvalidInputError, match="cannot read"):
        Profile.load(tmp_path / "missing.json")


def test_opencv_yaml_is_read_by_opencv(tmp_path: Path) -> None:
    """Reference: cv2.FileStorage parses what we write."""
    K = Intrinsics(832.5, 0.0, 832.53, 303.959, 206.585)
    profile = Profile(K, sample_model("opencv5"), (640, 480))
    path = tmp_path / "camera.yml"
    path.write_text(to_opencv_yaml(profile))
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("camera_matrix").mat(), K.K)
    np.testing.assert_allclose(
        fs.getNode("distortion_coefficients").mat().ravel(), sample_model("opencv5").vector
    )
    fs.release()
    again = from_opencv_yaml(path.read_text())
    assert again.model.params == pytest.approx(profile.model.params)


def test_ros_yaml_roundtrip_and_r2r4_comes_back_as_r2r4() -> None:
    profile = Profile(HD, make_model("r2r4", {"k1": -0.3, "k2": 0.1}), HD_SIZE)
    again = from_ros_yaml(to_ros_yaml(profile, camera_name="cam"))
    assert again.model.id == "r2r4" and again.model.params == pytest.approx(profile.model.params)
    np.testing.assert_allclose(again.intrinsics.K, HD.K)


@pytest.mark.parametrize("model_id", ["piecewise", "r1r2"])
def test_models_opencv_cannot_express_are_refused_with_the_reason(model_id: str) -> None:
    profile = Profile(HD, sample_model(model_id), HD_SIZE)
    for export in (to_opencv_yaml, to_ros_yaml):
        with pytest.raises(InvalidInputError, match=rf"{model_id}.*cannot be written"):
            export(profile)


def test_intrinsics_for_a_resized_image_match_resized_projection() -> None:
    """Independent check: project at full size, resize the pixel coordinates by hand."""
    profile = Profile(HD, sample_model("piecewise"), HD_SIZE)
    half = profile.intrinsics_for(960, 540)
    xy = np.random.default_rng(2).uniform(-0.5, 0.5, (20, 2))
    full = HD.pixels_from_normalized(xy)
    np.testing.assert_allclose(
        half.pixels_from_normalized(xy), (full + 0.5) * 0.5 - 0.5, atol=1e-12
    )
    assert profile.intrinsics_for(*HD_SIZE) == HD


# -- the covered field ----------------------------------------------------------------------


def test_covered_field_is_the_hull_of_the_calibration_corners() -> None:
    # A simulated calibration: its covariance's coverage hull against cv2.pointPolygonTest
    # of the same stored polygon, on a grid over the image and its four corners.
    p = covered_profile()
    w, h = p.image_size
    u, v = np.meshgrid(np.linspace(0, w - 1, 23), np.linspace(0, h - 1, 29))
    pixels = np.column_stack([u.ravel(), v.ravel()])
    field = p.covered_field(pixels)
    inside, clear = inside_hull(p, pixels)
    assert field.covered is not None and field.covered.shape == (len(pixels),)
    np.testing.assert_array_equal(field.covered[clear], inside[clear])
    assert inside.any() and not inside.all()
    corners = [[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]]
    at_corners = p.covered_field(corners).covered
    assert at_corners is not None and not at_corners.any()
    assert p.covered_field([[w / 2, h / 2]]).covered == np.array([True])
    # the same pixels of an image resized to twice the size are the same verdicts
    twice = p.covered_field((pixels + 0.5) * 2 - 0.5, (2 * w, 2 * h)).covered
    assert twice is not None
    np.testing.assert_array_equal(twice[clear], inside[clear])
    # the sentence states the corners' field and the image corners', as the rays measure them
    assert field.sentence is not None and field.sentence.isascii()
    reached, at = sentence_angles(field.sentence)
    want_reached, want_at = field_angles(p)
    assert abs(reached - want_reached) <= 0.15 and abs(at - want_at) <= 0.051
    assert reached < at  # the image corners lie beyond what the corners covered


def test_covered_field_of_an_imported_profile_is_not_known() -> None:
    imported = from_opencv_yaml(to_opencv_yaml(covered_profile()))
    field = imported.covered_field([[10.0, 10.0]])
    assert field.covered is None and field.sentence is None
    assert Profile(Intrinsics(500, 0, 500, 320, 240), make_model("r2r4"), (640, 480)).covered_field(
        [[0, 0]]
    ) == CoveredField(None, None)
