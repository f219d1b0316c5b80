"""The HTTP API in-process (TestClient): profiles, their OpenCV and ROS formats, versions
and activation, and an unchanged store after every refused request."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml
from fastapi.testclient import TestClient

from calib import Intrinsics
from calib.models import make_model
from calib.profiles import Profile, from_opencv_yaml, to_opencv_yaml, to_ros_yaml
from calib.profiles.approximate import approximate_closed_form
from tests.support import boards
from tests.support.service import (
    assert_error,
)

# -- profiles ---------------------------------------------------------------------------


def test_profile_json_is_the_stored_document(client: TestClient, camera: str) -> None:
    r = client.get(f"/cameras/{camera}/profile")
    assert r.status_code == 200 and r.headers["x-profile-version"] == "1"
    assert r.text == boards.true_profile().to_json()  # byte for byte what the CLI writes
    versions = client.get(f"/cameras/{camera}/profile/versions").json()
    assert [(v["version"], v["active"], v["source"]) for v in versions] == [(1, True, "import")]


def test_profile_exports_to_opencv_and_ros(client: TestClient, camera: str, tmp_path: Path) -> None:
    r = client.get(f"/cameras/{camera}/profile", params={"format": "opencv-yaml"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/yaml")
    path = tmp_path / "cam.yaml"
    path.write_bytes(r.content)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)  # OpenCV itself reads it
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), boards.K_TRUE.K)
    np.testing.assert_array_equal(
        fs.getNode("distortion_coefficients").mat().ravel(), [-0.18, 0.05, 0.0, 0.0, 0.0]
    )
    assert fs.getNode("image_width").real() == 640
    fs.release()
    ros = client.get(f"/cameras/{camera}/profile", params={"format": "ros-yaml"}).text
    doc = yaml.safe_load(ros)  # ROS's camera_info layout, parsed by a YAML library
    assert doc["distortion_model"] == "plumb_bob" and doc["camera_name"] == "line3-cam1"
    assert doc["distortion_coefficients"] == {"rows": 1, "cols": 5, "data": [-0.18, 0.05, 0, 0, 0]}
    assert doc["projection_matrix"]["cols"] == 4 and doc["image_height"] == 480


def test_profile_imports_opencv_and_ros_as_new_versions(client: TestClient, camera: str) -> None:
    other = Profile(boards.K_TRUE, make_model("r2r4", {"k1": -0.1, "k2": 0.01}), boards.SIZE)
    client.put(f"/cameras/{camera}/profile", content=other.to_json())  # version 2, active
    for fmt in ("opencv-yaml", "ros-yaml"):
        text = client.get(
            f"/cameras/{camera}/profile", params={"format": fmt, "version": 1}
        ).content
        r = client.put(f"/cameras/{camera}/profile", content=text)
        got = Profile.from_json(client.get(f"/cameras/{camera}/profile").content)
        assert (got.intrinsics, got.model.to_dict(), got.image_size) == (
            boards.K_TRUE,
            boards.LENS_TRUE.to_dict(),
            boards.SIZE,
        )
        # the YAML of version 1 holds version 1's very profile: that version, made active
        assert (r.status_code, r.json()["version"], r.json()["active"]) == (200, 1, True), r.text
        client.post(f"/cameras/{camera}/profile/activate", json={"version": 2})
    assert len(client.get(f"/cameras/{camera}/profile/versions").json()) == 2


def test_the_same_profile_imported_twice_is_one_version(client: TestClient, camera: str) -> None:
    """201 for a new document, 200 with the existing version for the same one (compared
    here by the versions list and the stored sha256 of what was sent)."""
    other = Profile(boards.K_TRUE, make_model("r1r2", {"k1": -0.05, "k2": -0.1}), boards.SIZE)
    yaml_text = yaml.safe_dump(
        {"image_width": 640, "image_height": 480, "camera_name": "x"}
    )  # not a calibration: refused, and no version either
    assert client.put(f"/cameras/{camera}/profile", content=yaml_text).status_code == 422
    first = client.put(f"/cameras/{camera}/profile", content=other.to_json())
    again = client.put(f"/cameras/{camera}/profile", content=other.to_json())
    assert (first.status_code, again.status_code) == (201, 200)
    assert again.json() == first.json()
    versions = client.get(f"/cameras/{camera}/profile/versions").json()
    assert [v["version"] for v in versions] == [1, 2]
    assert [v["rejected"] for v in versions] == [False, False]


def test_piecewise_cannot_be_exported_to_yaml(client: TestClient, camera: str) -> None:
    lens = make_model("piecewise", {"f1": 0.97, "d1": -0.08, "f2": 0.9}, r2=0.9)
    piecewise = Profile(boards.K_TRUE, lens, boards.SIZE)
    client.put(f"/cameras/{camera}/profile", content=piecewise.to_json())
    for fmt in ("opencv-yaml", "ros-yaml"):
        assert_error(
            client.get(f"/cameras/{camera}/profile", params={"format": fmt}),
            422,
            "invalid_input",
            "piecewise",
            "k1, k2, p1, p2, k3",
            "approximate=true",
        )
    assert (
        client.get(
            f"/cameras/{camera}/profile", params={"format": "opencv-yaml", "version": 1}
        ).status_code
        == 200
    )


def test_piecewise_yaml_by_approximation_is_as_close_as_opencv_says(
    client: TestClient, camera: str, tmp_path: Path
) -> None:
    """``?approximate=true``: OpenCV reads the YAML (cv2.FileStorage) and its own
    cv2.projectPoints of rays through the piecewise lens lands within the stated deviation
    of where the piecewise lens puts them (an independent check of the header)."""
    lens = make_model("piecewise", {"f1": 0.995, "d1": -0.01, "f2": 0.99}, r2=0.9)
    piecewise = Profile(boards.K_TRUE, lens, boards.SIZE)
    client.put(f"/cameras/{camera}/profile", content=piecewise.to_json())
    params: dict[str, Any] = {"format": "opencv-yaml", "approximate": "true"}
    r = client.get(f"/cameras/{camera}/profile", params={**params, "max_deviation_px": 1.0})
    assert r.status_code == 200, r.text
    stated = float(r.headers["x-approximation-max-px"])
    assert 0 < stated <= 1.0 and r.headers["etag"].endswith('-approx1"')
    path = tmp_path / "approx.yaml"
    path.write_text(r.text)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    fs.release()
    u, v = np.meshgrid(
        np.linspace(0, boards.SIZE[0] - 1, 17), np.linspace(0, boards.SIZE[1] - 1, 13)
    )
    raw = np.stack([u.ravel(), v.ravel()], -1)
    xy, ok = lens.undistort(boards.K_TRUE.normalized_from_pixels(raw))
    rays = np.concatenate([xy[ok], np.ones((int(ok.sum()), 1))], -1)
    projected, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, dist)
    deviation = np.linalg.norm(projected.reshape(-1, 2) - raw[ok], axis=-1)
    assert deviation.max() <= stated + 1e-6
    # a limit the lens cannot meet: refused, naming it
    assert_error(
        client.get(f"/cameras/{camera}/profile", params={**params, "max_deviation_px": 1e-6}),
        422,
        "invalid_input",
        "limit of 1e-06 px",
    )


def test_activate_rolls_back_and_forward(client: TestClient, camera: str) -> None:
    other = Profile(boards.K_TRUE, make_model("r2r4", {"k1": -0.1, "k2": 0.0}), boards.SIZE)
    client.put(f"/cameras/{camera}/profile", content=other.to_json())
    assert client.post(f"/cameras/{camera}/profile/activate", json={"version": 1}).json()["active"]
    r = client.get(f"/cameras/{camera}/profile")
    assert r.headers["x-profile-version"] == "1" and r.text == boards.true_profile().to_json()
    client.post(f"/cameras/{camera}/profile/activate", json={"version": 2})
    assert client.get(f"/cameras/{camera}/profile").headers["x-profile-version"] == "2"


@pytest.mark.parametrize(
    ("method", "path", "kwargs", "status", "words"),
    [
        ("put", "/cameras/{c}/profile", {"content": b""}, 422, ["empty"]),
        ("put", "/cameras/{c}/profile", {"content": b'{"model": "r2r4"}'}, 422, ["missing"]),
        ("put", "/cameras/{c}/profile", {"content": b"{broken"}, 422, ["JSON"]),
        ("put", "/cameras/{c}/profile", {"content": b"\xff\xfe\x00"}, 422, []),
        (
            "put",
            "/cameras/{c}/profile",
            {"content": b"camera_matrix: 3"},
            422,
            ["distortion_coefficients"],
        ),
        (
            "put",
            "/cameras/{c}/profile",
            {"content": b"distortion_model: fov\ncamera_matrix: {}\ndistortion_coefficients: {}"},
            422,
            ["fov", "plumb_bob", "equidistant"],
        ),
        ("put", "/cameras/{c}/profile?format=ros-yaml", {"content": b"[1, 2]"}, 422, ["mapping"]),
        (
            "put",
            "/cameras/nope/profile",
            {"content": boards.true_profile().to_json()},
            404,
            ["nope"],
        ),
        ("get", "/cameras/{c}/profile?version=9", {}, 404, ["version 9"]),
        ("get", "/cameras/{c}/profile?version=0", {}, 422, ["version"]),
        ("get", "/cameras/{c}/profile?format=xml", {}, 422, ["format"]),
        ("get", "/cameras/nope/profile", {}, 404, ["nope"]),
        ("post", "/cameras/{c}/profile/activate", {"json": {"version": 5}}, 404, ["version 5"]),
        ("post", "/cameras/{c}/profile/activate", {"json": {"version": "x"}}, 422, ["version"]),
        ("post", "/cameras/{c}/profile/activate", {"json": {}}, 422, ["version"]),
    ],
)
def test_profile_bad_requests(
    client: TestClient,
    camera: str,
    unchanged: None,
    method: str,
    path: str,
    kwargs: dict[str, Any],
    status: int,
    words: list[str],
) -> None:
    r = getattr(client, method)(path.format(c=camera), **kwargs)
    assert_error(r, status, {404: "not_found", 422: "invalid_input"}[status], *words)


def test_profile_with_nan_intrinsics_is_rejected(
    client: TestClient, camera: str, unchanged: None
) -> None:
    doc = boards.true_profile().to_dict()
    doc["intrinsics"]["alpha"] = float("nan")
    text = json.dumps(doc)  # Python writes NaN, which is not JSON; both must be refused
    assert_error(client.put(f"/cameras/{camera}/profile", content=text), 422, "invalid_input")


# -- wide-angle lenses ------------------------------------------------------------------------

#: A wide lens (OpenCV's fisheye model, the corners about 110 degrees off axis).
WIDE = Profile(
    Intrinsics(250.0, 0.0, 250.0, 319.5, 319.5),
    make_model("kannala-brandt", [-0.0131, 0.0018, -0.0009, 0.0001]),
    (640, 640),
)


def test_fisheye_yaml_imports_exports_and_approximates(client: TestClient, camera: str) -> None:
    """Fisheye YAML in and out exactly (cv2.FileStorage reads what is served, PyYAML the ROS
    layout); JSON with ``approximate=true`` is the closest piecewise-theta lens, its stated
    deviation calib.profiles.approximate's own figure."""
    assert client.put(f"/cameras/{camera}/profile", content=to_opencv_yaml(WIDE)).status_code == 201
    stored = Profile.from_json(client.get(f"/cameras/{camera}/profile").content)
    assert stored.model.to_dict() == WIDE.model.to_dict() and stored.intrinsics == WIDE.intrinsics
    text = client.get(f"/cameras/{camera}/profile", params={"format": "opencv-yaml"}).text
    fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    assert fs.getNode("distortion_model").string() == "fisheye"
    assert (
        fs.getNode("distortion_coefficients").mat().ravel().tolist() == WIDE.model.vector.tolist()
    )
    fs.release()
    ros = yaml.safe_load(
        client.get(f"/cameras/{camera}/profile", params={"format": "ros-yaml"}).text
    )
    assert ros["distortion_model"] == "equidistant"
    assert ros["distortion_coefficients"]["data"] == WIDE.model.vector.tolist()
    r = client.get(f"/cameras/{camera}/profile", params={"approximate": "true"})
    assert r.status_code == 200, r.text
    expected = approximate_closed_form(WIDE)
    closed = Profile.from_json(r.content)
    assert closed.model.id == r.headers["x-approximation-model"] == "piecewise-theta"
    np.testing.assert_allclose(closed.model.vector, expected.profile.model.vector)
    assert float(r.headers["x-approximation-max-px"]) == pytest.approx(
        expected.max_deviation_px, rel=1e-5
    )
    assert r.headers["etag"].endswith('-approx0.05"')
    # the piecewise-theta lens itself: refused as YAML unless approximated (by kannala-brandt)
    client.put(f"/cameras/{camera}/profile", content=closed.to_json())
    assert_error(
        client.get(f"/cameras/{camera}/profile", params={"format": "opencv-yaml"}),
        422,
        "invalid_input",
        "piecewise-theta",
        "approximate=true",
    )
    r = client.get(
        f"/cameras/{camera}/profile", params={"format": "opencv-yaml", "approximate": "true"}
    )
    assert r.status_code == 200 and from_opencv_yaml(r.text).model.id == "kannala-brandt"


def test_a_fisheye_yaml_with_the_wrong_count_is_422_naming_it(
    client: TestClient, camera: str
) -> None:
    before = client.get(f"/cameras/{camera}/profile/versions").json()
    doc = yaml.safe_load(to_ros_yaml(WIDE))
    doc["distortion_coefficients"] = {"rows": 1, "cols": 5, "data": [0.01, 0.0, 0.0, 0.0, 0.0]}
    assert_error(
        client.put(f"/cameras/{camera}/profile", content=yaml.safe_dump(doc)),
        422,
        "invalid_input",
        "4 distortion coefficients (k1, k2, k3, k4), got 5",
    )
    fs = cv2.FileStorage(".yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("image_width", 640)
    fs.write("image_height", 640)
    fs.write("distortion_model", "fisheye")
    fs.write("camera_matrix", WIDE.intrinsics.K)
    fs.write("distortion_coefficients", np.array([[-0.01], [0.001], [0.0]]))
    r = client.put(f"/cameras/{camera}/profile", content=fs.releaseAndGetString())
    assert_error(r, 422, "invalid_input", "got 3")
    assert client.get(f"/cameras/{camera}/profile/versions").json() == before
