"""Uploads are checked from their image headers: the request decodes no pixels of a
format whose header says its size (the job decodes them), and an image over the pixel
limit is 413 in every format OpenCV reads, PAM and Radiance HDR too (whose headers
Pillow does not read: service.imageinfo reads them).

In-process (TestClient). The over-limit files are headers with a few bytes after them:
their declared size is what is refused, nothing is allocated.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.api import uploads
from service.imageinfo import image_header
from service.main import create_app
from tests.support.service import FORM, assert_error, files, make_settings

MAX_PIXELS = 1_000_000
#: 2000 x 1000 = 2 Mpx declared, twice the limit.
PAM = b"P7\nWIDTH 2000\nHEIGHT 1000\nDEPTH 1\nMAXVAL 255\nTUPLTYPE GRAYSCALE\nENDHDR\n" + bytes(64)
HDR = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 1000 +X 2000\n" + bytes(64)


@pytest.fixture(scope="module")
def http(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = make_settings(tmp_path_factory.mktemp("headers"), max_image_pixels=MAX_PIXELS)
    with TestClient(create_app(settings)) as c:
        assert c.post("/cameras", json={"id": "cam"}).status_code == 201
        yield c


def _encoded(ext: str, image: np.ndarray[Any, Any]) -> bytes:
    ok, buf = cv2.imencode(ext, image)
    assert ok
    return buf.tobytes()


@pytest.mark.parametrize("name, data", [("big.pam", PAM), ("big.hdr", HDR)])
def test_over_limit_pam_and_hdr_are_413_as_other_formats(
    http: TestClient, name: str, data: bytes
) -> None:
    r = http.post("/cameras/cam/calibrations", files=files([(name, data)]), data=FORM)
    assert_error(r, 413, "too_large", f"image {name!r} is 2000x1000 = 2000000 pixels")
    assert "OpenCV" not in r.json()["detail"]


def test_the_pam_and_hdr_headers_are_read_as_opencv_writes_them() -> None:
    """OpenCV's own encoders write the files (the reference): the size read from the
    header is the decoded array's."""
    gray = np.zeros((30, 50), np.uint8)
    color = np.zeros((30, 50, 3), np.float32)
    for data in (_encoded(".pam", gray), _encoded(".hdr", color)):
        header = image_header(data)
        decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        assert header is not None and header.decodable
        assert (header.height, header.width) == decoded.shape[:2]


def test_an_upload_of_known_formats_decodes_no_pixels(
    http: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The request checks size, count and common size from the headers (a 16-bit PNG,
    a JPEG); decoding is the job's (here it would fail the request)."""

    def no_decoding(data: bytes, name: str) -> Any:
        raise AssertionError(f"{name} decoded inside the request")

    monkeypatch.setattr(uploads, "decode_image", no_decoding)
    deep = _encoded(".png", np.full((480, 640), 40000, np.uint16))
    jpeg = _encoded(".jpg", np.zeros((480, 640), np.uint8))
    plain = _encoded(".png", np.zeros((480, 640), np.uint8))
    r = http.post(
        "/cameras/cam/calibrations",
        files=files([("a.png", deep), ("b.jpg", jpeg), ("c.png", plain)]),
        data=FORM,
    )
    assert r.status_code == 202, r.text
    mixed = files([("a.png", deep), ("c.png", _encoded(".png", np.zeros((10, 10), np.uint8)))])
    r = http.post("/cameras/cam/calibrations", files=mixed, data=FORM)
    assert r.status_code == 422 and "640x480" in r.json()["detail"], r.text  # sizes, unread
