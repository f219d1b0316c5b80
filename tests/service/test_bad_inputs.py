"""The bad-input corpus of the hardening issue, where test_api.py and test_jobs.py leave gaps.

Already covered there (and not repeated here): not an image, truncated PNG,
a 100000x100000 PNG header, empty and zero-byte images, wrong pattern strings,
square size <= 0, boards not found, mixed image sizes, points files with
mismatched counts or NaN, unknown camera, unknown version of profile and maps,
bad camera ids on create, alpha outside [0, 1] for maps, a map over the limit,
and a piecewise profile exported to YAML. Here: truncated JPEGs, JPEG
decompression bombs, zero-byte and non-finite points files, absurd patterns,
unknown versions and bad camera ids on every route, and alpha on undistort.
Each answer is the right 4xx with ``{"error", "detail"}`` naming the problem,
and the store is unchanged afterwards.
"""

from __future__ import annotations

import struct
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from tests.support import boards
from tests.support.service import FORM, assert_error, files, png_header, raw_view

#: Every route under /cameras/{camera_id}: (method, path after the id, request keywords).
CAMERA_ROUTES: list[tuple[str, str, dict[str, Any]]] = [
    ("get", "", {}),
    ("delete", "", {}),
    ("get", "/profile", {}),
    ("put", "/profile", {"content": boards.true_profile().to_json()}),
    ("get", "/profile/versions", {}),
    ("post", "/profile/activate", {"json": {"version": 1}}),
    ("get", "/calibrations", {}),
    ("post", "/calibrations", {"data": FORM}),
    ("get", "/maps", {}),
    ("post", "/undistort", {"content": b"x", "headers": {"content-type": "image/png"}}),
    ("post", "/undistort-points", {"json": {"points": [[1.0, 2.0]]}}),
    ("post", "/distort-points", {"json": {"points": [[1.0, 2.0]]}}),
]


def jpeg(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    return buf.tobytes()


def jpeg_header(width: int, height: int) -> bytes:
    """A JPEG start (SOI, baseline SOF0) that declares width x height, and no image data."""
    sof = struct.pack(">BHHB", 8, height, width, 1) + bytes([1, 0x11, 0])
    return b"\xff\xd8" + b"\xff\xc0" + struct.pack(">H", len(sof) + 2) + sof + b"\xff\xd9"


def board_jpegs() -> list[tuple[str, bytes]]:
    return [
        (name.replace(".png", ".jpg"), jpeg(cv2.imdecode(np.frombuffer(data, np.uint8), 0)))
        for name, data in boards.board_pngs(5)
    ]


def points_upload(text: bytes) -> dict[str, tuple[str, bytes, str]]:
    return {"points": ("p.json", text, "application/json")}


# -- images -------------------------------------------------------------------------------


@pytest.mark.parametrize("keep", [0.5, 0.9])
def test_undistort_rejects_truncated_jpeg(
    client: TestClient, camera: str, unchanged: None, keep: float
) -> None:
    data = jpeg(raw_view())
    cut = data[: int(len(data) * keep)]
    r = client.post(
        f"/cameras/{camera}/undistort", content=cut, headers={"content-type": "image/jpeg"}
    )
    assert_error(r, 422, "invalid_input", "cannot be decoded")


def test_calibration_rejects_truncated_jpeg(
    client: TestClient, camera: str, unchanged: None
) -> None:
    images = board_jpegs()
    _, data = images[-1]
    uploads = [*files(images[:-1]), ("images", ("cut.jpg", data[: len(data) - 200], "image/jpeg"))]
    r = client.post(f"/cameras/{camera}/calibrations", files=uploads, data=FORM)
    assert_error(r, 422, "invalid_input", "cut.jpg")


@pytest.mark.parametrize("route", ["calibrations", "verify"])
def test_uploads_with_the_same_file_name_are_refused(
    client: TestClient, camera: str, unchanged: None, route: str
) -> None:
    # each name names its view in the results (detections, per-view RMS, outliers):
    # two files of one name would merge two views into one entry
    (name, data), *others = board_jpegs()
    uploads = [*files(others), *files([(name, data)]), *files([(name, data)])]
    r = client.post(f"/cameras/{camera}/{route}", files=uploads, data=FORM)
    assert_error(r, 422, "invalid_input", "distinct", f"{name!r} 2 times")


def test_undistort_rejects_jpeg_decompression_bomb(
    client: TestClient, camera: str, unchanged: None
) -> None:
    r = client.post(
        f"/cameras/{camera}/undistort",
        content=jpeg_header(60000, 60000),
        headers={"content-type": "image/jpeg"},
    )
    assert_error(r, 413, "too_large", "60000x60000")


def test_calibration_rejects_jpeg_decompression_bomb(
    client: TestClient, camera: str, unchanged: None
) -> None:
    bomb = ("images", ("bomb.jpg", jpeg_header(60000, 60000), "image/jpeg"))
    r = client.post(
        f"/cameras/{camera}/calibrations", files=[*files(board_jpegs()[:3]), bomb], data=FORM
    )
    assert_error(r, 413, "too_large", "bomb.jpg", "60000x60000")


def test_undistort_rejects_zero_byte_multipart_image(
    client: TestClient, camera: str, unchanged: None
) -> None:
    r = client.post(f"/cameras/{camera}/undistort", files={"image": ("z.png", b"", "image/png")})
    assert_error(r, 422, "invalid_input", "empty")


def test_undistort_rejects_png_bomb_in_multipart(
    client: TestClient, camera: str, unchanged: None
) -> None:
    bomb = png_header(100000, 100000)
    r = client.post(f"/cameras/{camera}/undistort", files={"image": ("b.png", bomb, "image/png")})
    assert_error(r, 413, "too_large", "100000x100000")


@pytest.mark.parametrize("alpha", ["-0.01", "1.01", "nan", "inf", "-inf", "one"])
def test_undistort_rejects_alpha_outside_unit_interval(
    client: TestClient, camera: str, unchanged: None, alpha: str
) -> None:
    r = client.post(
        f"/cameras/{camera}/undistort",
        params={"alpha": alpha},
        content=cv2.imencode(".png", raw_view())[1].tobytes(),
        headers={"content-type": "image/png"},
    )
    assert_error(r, 422, "invalid_input", "alpha")


# -- calibration forms and points files -------------------------------------------------------


@pytest.mark.parametrize(
    ("form", "words"),
    [
        ({"pattern": "99999999999x6"}, ["99999999999x6", "1000"]),
        ({"pattern": "1001x6"}, ["1001x6"]),
        ({"pattern": "9x6x2"}, ["9x6"]),
        ({"pattern": ""}, ["pattern"]),
        ({"square_size": "inf"}, ["square_size"]),
        ({"square_size": "-0.0"}, ["square_size"]),
        ({"segments": "17"}, ["segments"]),
        ({"model": "piecewise-x"}, ["piecewise-x"]),
        ({"model": "piecewise-99999"}, ["segments", "[1, 16]"]),
        ({"model": "r2r4-3"}, ["r2r4", "no segments"]),
        ({"model": "piecewise-3", "segments": "4"}, ["disagree"]),
    ],
)
def test_calibration_rejects_bad_form(
    client: TestClient,
    camera: str,
    unchanged: None,
    board_images: list[tuple[str, bytes]],
    form: dict[str, str],
    words: list[str],
) -> None:
    r = client.post(
        f"/cameras/{camera}/calibrations", files=files(board_images[:3]), data={**FORM, **form}
    )
    assert_error(r, 422, "invalid_input", *words)


_VIEW = '{"name": "a", "image_points": [[1, 2], [3, 4], [5, 6]]}'
_OBJECT = "[[0, 0], [1, 0], [0, 1]]"


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (b"", ["p.json", "JSON"]),
        (b"   \n", ["p.json", "JSON"]),
        (
            f'{{"image_size": [640, 480], "object_points": [[Infinity, 0], [1, 0], [0, 1]], "views": [{_VIEW}]}}'.encode(),
            ["object_points[0]", "finite"],
        ),
        (
            f'{{"image_size": [640, 480], "object_points": {_OBJECT}, "views": [{{"name": "a", "image_points": [[1, 2], [3, -Infinity], [5, 6]]}}]}}'.encode(),
            ["image_points[1]", "finite"],
        ),
        (
            f'{{"image_size": [640, 480], "object_points": {_OBJECT}, "views": [{{"name": "a", "image_points": [[1, 2], [3, 4]]}}]}}'.encode(),
            ["2 points", "3"],
        ),
        (
            f'{{"image_size": [0, 480], "object_points": {_OBJECT}, "views": [{_VIEW}]}}'.encode(),
            ["image_size"],
        ),
        (
            f'{{"image_size": [640, 480], "object_points": {_OBJECT}, "views": [{_VIEW}, {_VIEW}]}}'.encode(),
            ["duplicate", "'a'"],
        ),
        (b'["not", "an", "object"]', ["JSON object"]),
    ],
)
def test_calibration_rejects_bad_points_file(
    client: TestClient, camera: str, unchanged: None, text: bytes, words: list[str]
) -> None:
    r = client.post(
        f"/cameras/{camera}/calibrations", files=points_upload(text), data={"model": "r2r4"}
    )
    assert_error(r, 422, "invalid_input", *words)


# -- unknown camera, unknown version, invalid ids on every route ---------------------------------


def test_unknown_camera_on_every_route(client: TestClient, camera: str, unchanged: None) -> None:
    for method, tail, kwargs in CAMERA_ROUTES:
        r = getattr(client, method)(f"/cameras/no-such-cam{tail}", **kwargs)
        assert_error(r, 404, "not_found", "no-such-cam")


@pytest.mark.parametrize("bad_id", ["x" * 65, "a\\b", "a b", "caméra", "a%00b", "a;b", "~root"])
def test_invalid_camera_id_on_every_route(
    client: TestClient, camera: str, unchanged: None, bad_id: str
) -> None:
    for method, tail, kwargs in CAMERA_ROUTES:
        r = getattr(client, method)(f"/cameras/{bad_id}{tail}", **kwargs)
        assert_error(r, 422, "invalid_input", "camera_id")


@pytest.mark.parametrize("bad_id", [".", "..", "...", ".hidden", "-rf", "_x"])
def test_camera_id_must_start_with_a_letter_or_digit(
    client: TestClient, unchanged: None, bad_id: str
) -> None:
    # "." and ".." would be resolved away in a URL path: such a camera could be made but
    # never read or deleted again (GET /cameras/.. is GET /)
    assert_error(client.post("/cameras", json={"id": bad_id}), 422, "invalid_input", "id")


@pytest.mark.parametrize("bad_id", ["a/b", "..%2F..%2Fetc", "%2E%2E", "%2E", "a%2Fb"])
def test_camera_id_with_path_separators_is_no_camera(
    client: TestClient, camera: str, unchanged: None, bad_id: str
) -> None:
    for method, tail, kwargs in CAMERA_ROUTES:
        r = getattr(client, method)(f"/cameras/{bad_id}{tail}", **kwargs)
        assert r.status_code in (404, 405, 422), (method, tail, r.status_code, r.text)
        assert set(r.json()) == {"error", "detail"}


@pytest.mark.parametrize(
    ("method", "tail", "kwargs"),
    [
        ("post", "/undistort", {"content": b"x", "headers": {"content-type": "image/png"}}),
        ("post", "/undistort-points", {"json": {"points": [[1.0, 2.0]]}}),
        ("post", "/distort-points", {"json": {"points": [[1.0, 2.0]]}}),
        ("get", "/maps", {}),
        ("get", "/profile", {}),
    ],
)
def test_unknown_version_on_every_route(
    client: TestClient, camera: str, unchanged: None, method: str, tail: str, kwargs: dict[str, Any]
) -> None:
    r = getattr(client, method)(f"/cameras/{camera}{tail}", params={"version": 7}, **kwargs)
    assert_error(r, 404, "not_found", "version 7")
    for version in (0, -1, 2**31, 2**64, "one"):
        r = getattr(client, method)(
            f"/cameras/{camera}{tail}", params={"version": version}, **kwargs
        )
        assert_error(r, 422, "invalid_input", "version")


@pytest.mark.parametrize("version", [0, 2**31, 2**64, 1.5, None])
def test_activate_rejects_out_of_range_version(
    client: TestClient, camera: str, unchanged: None, version: Any
) -> None:
    r = client.post(f"/cameras/{camera}/profile/activate", json={"version": version})
    assert_error(r, 422, "invalid_input", "version")


@pytest.mark.parametrize("count", [1, 2])
def test_calibration_with_fewer_images_than_views_needed_is_refused_at_the_door(
    client: TestClient, camera: str, unchanged: None, count: int
) -> None:
    """Zhang's method needs three planes (calib.targets.views.MIN_VIEWS): a one-image upload
    is a 422 naming the minimum, not a 202 whose job fails later; nothing is stored."""
    r = client.post(
        f"/cameras/{camera}/calibrations", files=files(board_jpegs()[:count]), data=FORM
    )
    assert_error(r, 422, "invalid_input", "at least 3 images", f"got {count}")
