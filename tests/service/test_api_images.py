"""The HTTP API in-process (TestClient): corrected images and points, and their errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from calib import Intrinsics, undistort_points_to_rays
from calib.maps import build_maps
from calib.models import make_model
from calib.profiles import Profile
from tests.support import boards
from tests.support.lenses import covered_profile, field_angles, inside_hull, sentence_angles
from tests.support.service import (
    assert_error,
    png,
    png_header,
    raw_view,
    store_of,
)

# -- images -------------------------------------------------------------------------------------


def expected_correction(
    image: np.ndarray, interpolation: int = cv2.INTER_LINEAR, alpha: float | None = None
) -> np.ndarray:
    t = build_maps(boards.K_TRUE, boards.LENS_TRUE, boards.SIZE, alpha=alpha)
    return cv2.remap(image, t.map1, t.map2, interpolation, borderMode=cv2.BORDER_CONSTANT)


@pytest.mark.parametrize("interpolation", ["nearest", "linear", "cubic", "lanczos4", "lanczos"])
def test_undistort_png_equals_in_process_remap(
    client: TestClient, camera: str, interpolation: str
) -> None:
    image = raw_view()
    r = client.post(
        f"/cameras/{camera}/undistort",
        params={"interpolation": interpolation, "alpha": 0.25},
        content=png(image),
        headers={"content-type": "image/png"},
    )
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    got = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED)
    flag = {
        "nearest": cv2.INTER_NEAREST,
        "linear": cv2.INTER_LINEAR,
        "cubic": cv2.INTER_CUBIC,
        "lanczos4": cv2.INTER_LANCZOS4,
        "lanczos": cv2.INTER_LANCZOS4,  # the API's first name for it, still accepted
    }[interpolation]
    np.testing.assert_array_equal(got, expected_correction(image, flag, 0.25))


def test_interpolation_names_are_calib_maps_names() -> None:
    # the API's query values are exactly the library's table (one list of names)
    from typing import get_args

    from calib.maps import INTERPOLATIONS
    from service.api.images import Interpolation

    assert set(get_args(Interpolation)) == set(INTERPOLATIONS)


def test_undistort_multipart_and_jpeg(client: TestClient, camera: str) -> None:
    image = raw_view()
    _, jpg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])
    r = client.post(
        f"/cameras/{camera}/undistort", files={"image": ("raw.jpg", jpg.tobytes(), "image/jpeg")}
    )
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    got = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    want = expected_correction(cv2.imdecode(jpg, cv2.IMREAD_COLOR))
    assert (
        got.shape == want.shape and np.abs(got.astype(int) - want).mean() < 2.0
    )  # JPEG re-encoding
    r = client.post(
        f"/cameras/{camera}/undistort",
        params={"format": "png"},
        content=jpg.tobytes(),
        headers={"content-type": "image/jpeg"},
    )
    np.testing.assert_array_equal(
        cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR), want
    )


@pytest.mark.parametrize(
    ("body", "headers", "status", "code", "words"),
    [
        (b"", {"content-type": "image/png"}, 422, "invalid_input", ["empty"]),
        (b"not an image at all", {"content-type": "image/png"}, 422, "invalid_input", ["decoded"]),
        (b"hello", {"content-type": "text/plain"}, 415, "unsupported_media_type", ["image/jpeg"]),
        (
            png_header(100000, 100000),
            {"content-type": "image/png"},
            413,
            "too_large",
            ["100000x100000"],
        ),
    ],
)
def test_undistort_bad_images(
    client: TestClient,
    camera: str,
    unchanged: None,
    body: bytes,
    headers: dict[str, str],
    status: int,
    code: str,
    words: list[str],
) -> None:
    assert_error(
        client.post(f"/cameras/{camera}/undistort", content=body, headers=headers),
        status,
        code,
        *words,
    )


def test_undistort_truncated_png_and_bad_multipart(
    client: TestClient, camera: str, unchanged: None
) -> None:
    data = png(raw_view())
    assert_error(
        client.post(
            f"/cameras/{camera}/undistort",
            content=data[: len(data) // 3],
            headers={"content-type": "image/png"},
        ),
        422,
        "invalid_input",
    )
    assert_error(
        client.post(f"/cameras/{camera}/undistort", files={"other": ("x.png", data, "image/png")}),
        422,
        "invalid_input",
        "'image'",
    )
    assert_error(
        client.post(f"/cameras/{camera}/undistort", params={"alpha": 3}, content=data),
        422,
        "invalid_input",
        "alpha",
    )
    assert_error(client.post("/cameras/nope/undistort", content=data), 404, "not_found")


# -- points ---------------------------------------------------------------------------------------


def test_points_round_trip(client: TestClient, camera: str) -> None:
    K = boards.K_TRUE
    pixels = [[10.0, 20.0], [K.u0, K.v0], [600.0, 450.0]]
    und = client.post(f"/cameras/{camera}/undistort-points", json={"points": pixels}).json()
    assert und["valid"] == [True, True, True] and und["version"] == 1
    back = client.post(f"/cameras/{camera}/distort-points", json={"points": und["points"]}).json()
    np.testing.assert_allclose(back["points"], pixels, atol=1e-6)
    norm = client.post(
        f"/cameras/{camera}/undistort-points", json={"points": pixels, "output": "normalized"}
    ).json()
    back = client.post(
        f"/cameras/{camera}/distort-points", json={"points": norm["points"], "input": "normalized"}
    ).json()
    np.testing.assert_allclose(back["points"], pixels, atol=1e-6)
    np.testing.assert_allclose(norm["points"][1], [0.0, 0.0], atol=1e-12)


def test_points_beyond_the_valid_radius_are_null(client: TestClient, camera: str) -> None:
    # f(r) = 1 - 0.3 r^2: r f(r) increases only up to r = 1/sqrt(0.9), r_d = 0.70
    folding = Profile(boards.K_TRUE, make_model("r2r4", {"k1": -0.3, "k2": 0.0}), boards.SIZE)
    client.put(f"/cameras/{camera}/profile", content=folding.to_json())
    K = boards.K_TRUE
    far = [[K.u0 + K.alpha * 1.1, K.v0], [K.u0 + K.alpha * 1.0, K.v0]]
    r = client.post(f"/cameras/{camera}/distort-points", json={"points": far}).json()
    assert r["points"][0] == [None, None] and r["valid"] == [False, True] and r["version"] == 2
    r = client.post(
        f"/cameras/{camera}/undistort-points", json={"points": [[5000.0, 5000.0]]}
    ).json()
    assert r["valid"] == [False] and r["points"] == [[None, None]]
    assert (
        client.post(f"/cameras/{camera}/undistort-points", json={"points": []}).json()["points"]
        == []
    )


def test_points_as_rays_for_a_wide_angle_lens(client: TestClient, camera: str) -> None:
    # A fisheye profile (OpenCV fisheye coefficients) whose image corners are about
    # 115 degrees off axis; the reference is the library's undistort_points_to_rays.
    K = Intrinsics(200.0, 0.0, 200.0, 319.5, 239.5)
    lens = make_model("kannala-brandt", {"k1": -0.02, "k2": 0.003, "k3": -0.0005, "k4": 2e-5})
    put = client.put(f"/cameras/{camera}/profile", content=Profile(K, lens, (640, 480)).to_json())
    assert put.status_code == 201, put.text
    pixels = [[319.5, 239.5], [500.0, 239.5], [0.0, 0.0]]
    r = client.post(f"/cameras/{camera}/undistort-points", json={"points": pixels}).json()
    assert r["valid"] == [True, True, False] and r["invalid"] == 1
    assert "1 of 3" in r["message"] and "beyond 90 degrees" in r["message"]
    rays = client.post(
        f"/cameras/{camera}/undistort-points", json={"points": pixels, "output": "rays"}
    ).json()
    assert rays["valid"] == [True, True, True] and rays["invalid"] == 0
    assert rays["message"] is None and rays["camera_matrix"] is None
    want = undistort_points_to_rays(np.array(pixels), K, lens)
    np.testing.assert_allclose(rays["points"], want, atol=1e-12)
    assert rays["points"][2][2] < 0  # behind the image plane, still seen by the lens


def test_points_say_which_the_calibration_corners_covered(client: TestClient, camera: str) -> None:
    # A simulated calibration's profile: `covered` against cv2.pointPolygonTest of its stored
    # coverage polygon, for the raw pixels undistort-points takes and distort-points gives.
    # stored as a calibration stores it (an import through PUT drops the quality figures)
    p = covered_profile()
    store_of(client).add_profile_version(camera, p.to_json(), "calibration")
    w, h = p.image_size
    u, v = np.meshgrid(np.linspace(0, w - 1, 9), np.linspace(0, h - 1, 11))
    pixels = np.column_stack([u.ravel(), v.ravel()])
    inside, clear = inside_hull(p, pixels)
    assert inside[clear].any() and not inside[clear].all()
    und = client.post(f"/cameras/{camera}/undistort-points", json={"points": pixels.tolist()})
    got = und.json()
    np.testing.assert_array_equal(np.array(got["covered"])[clear], inside[clear])
    assert got["covered"][0] is False  # the image corner (0, 0): beyond the corners' reach
    reached, at = sentence_angles(got["field"])
    want_reached, want_at = field_angles(p)
    assert abs(reached - want_reached) <= 0.15 and abs(at - want_at) <= 0.051
    back = client.post(f"/cameras/{camera}/distort-points", json={"points": got["points"]}).json()
    raw = np.array(back["points"], dtype=np.float64)
    inside, clear = inside_hull(p, raw)
    np.testing.assert_array_equal(np.array(back["covered"])[clear], inside[clear])
    assert back["field"] == got["field"]
    # imported through PUT: the hull is kept, the quality figures (the angles) are not
    assert client.put(f"/cameras/{camera}/profile", content=p.to_json()).status_code == 201
    imported = client.post(f"/cameras/{camera}/undistort-points", json={"points": [[0, 0]]})
    assert imported.json()["covered"] == [False] and imported.json()["field"] is None


def test_points_of_a_profile_without_coverage_say_not_known(
    client: TestClient, camera: str
) -> None:
    # the fixture's camera holds an imported profile: no coverage hull, no field angles
    for route in ("undistort-points", "distort-points"):
        r = client.post(f"/cameras/{camera}/{route}", json={"points": [[10.0, 20.0]]}).json()
        assert r["covered"] is None and r["field"] is None


@pytest.mark.parametrize(
    "body",
    [
        b'{"points": [[NaN, 1.0]]}',
        b'{"points": [[Infinity, 1.0]]}',
        b'{"points": [[1.0]]}',
        b'{"points": [[1.0, 2.0, 3.0]]}',
        b'{"points": "x"}',
        b'{"points": [[1, 2]], "output": "meters"}',
        b"{}",
    ],
)
def test_points_bad_bodies(client: TestClient, camera: str, unchanged: None, body: bytes) -> None:
    for route in ("undistort-points", "distort-points"):
        r = client.post(
            f"/cameras/{camera}/{route}", content=body, headers={"content-type": "application/json"}
        )
        assert_error(r, 422, "invalid_input")


def test_undistort_of_a_resized_image_scales_the_profile_as_opencv_would(
    client: TestClient, camera: str
) -> None:
    """A 320x240 image of the 640x480 camera: corrected with the intrinsics scaled to it (the
    maps' rule). Reference: OpenCV's own cv2.initUndistortRectifyMap with the camera matrix
    scaled independently here ((u0 + 0.5) s - 0.5) and the r2r4 lens as (k1, k2, 0, 0, 0)."""
    half = cv2.resize(raw_view(), (320, 240), interpolation=cv2.INTER_AREA)
    r = client.post(
        f"/cameras/{camera}/undistort", content=png(half), headers={"content-type": "image/png"}
    )
    assert r.status_code == 200, r.text
    got = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED)
    K = boards.K_TRUE
    s = 0.5
    scaled = np.array(
        [
            [K.alpha * s, K.gamma * s, (K.u0 + 0.5) * s - 0.5],
            [0, K.beta * s, (K.v0 + 0.5) * s - 0.5],
            [0, 0, 1],
        ]
    )
    np.testing.assert_allclose(
        np.array(json.loads(r.headers["x-camera-matrix"])), scaled, atol=1e-9
    )
    dist = np.array([boards.LENS_TRUE.params["k1"], boards.LENS_TRUE.params["k2"], 0, 0, 0])
    m1, m2 = cv2.initUndistortRectifyMap(scaled, dist, None, scaled, (320, 240), cv2.CV_32FC1)
    want = cv2.remap(half, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    inner = (slice(8, -8), slice(8, -8))  # the border pixels depend on the last 1e-4 px
    assert got.shape == want.shape
    assert np.abs(got[inner].astype(int) - want[inner].astype(int)).max() <= 1


def test_undistort_of_another_aspect_ratio_is_corrected_with_a_warning(
    client: TestClient, camera: str
) -> None:
    """640x360 from a 640x480 camera is more often a crop than a resize: it is corrected as a
    resize (x and y scaled apart) and the answer says so in a Warning header (RFC 7234, 299);
    a uniform resize and the profile's own size carry none. The points say the same."""
    r = client.post(
        f"/cameras/{camera}/undistort",
        content=png(np.zeros((360, 640), np.uint8)),
        headers={"content-type": "image/png"},
    )
    assert r.status_code == 200, r.text
    warning = r.headers["warning"]
    assert warning.startswith('299 undistort "') and "640x360" in warning
    assert "not a uniform resize" in warning and "y by 0.75" in warning
    same = client.post(
        f"/cameras/{camera}/undistort",
        content=png(np.zeros((240, 320), np.uint8)),
        headers={"content-type": "image/png"},
    )
    assert same.status_code == 200 and "warning" not in same.headers
    points = client.post(
        f"/cameras/{camera}/undistort-points",
        params={"width": 640, "height": 360},
        json={"points": [[100.0, 80.0]]},
    )
    assert points.status_code == 200 and "not a uniform resize" in points.headers["warning"]
    maps = client.get(f"/cameras/{camera}/maps", params={"width": 640, "height": 360})
    assert maps.status_code == 200 and "not a uniform resize" in maps.headers["warning"]
