"""``GET maps?format=bin``: the binary maps format, read here by the byte table of docs/maps.md.

The header is unpacked at the documented offsets (not with service.maps_format's
struct), the tables compared with the .npz of the same request, which
test_api_maps.py compares with calib.maps.build_maps.
"""

from __future__ import annotations

import io
import struct
import zlib

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service import maps_format
from service.maps_format import MapsFormatError, decode
from tests.support.service import ROOT

BIN = "application/vnd.undistort.maps"


def documented_header(body: bytes) -> dict[str, object]:
    """The header fields at the offsets of the byte table in docs/maps.md."""

    def u32(off: int) -> int:
        return int(struct.unpack_from("<I", body, off)[0])

    def text(off: int, n: int) -> str:
        return body[off : off + n].rstrip(b"\0").decode()

    return {
        "magic": body[0:8],
        "format_version": u32(8),
        "header_size": u32(12),
        "crc32": u32(16),
        "profile_version": u32(20),
        "size": (u32(24), u32(28)),
        "cv_types": struct.unpack_from("<ii", body, 32),
        "nbytes": struct.unpack_from("<QQ", body, 40),
        "roi": struct.unpack_from("<4i", body, 56),
        "camera_matrix": np.array(struct.unpack_from("<9d", body, 72)).reshape(3, 3),
        "map_type": text(144, 16),
        "direction": text(160, 16),
        "alpha": struct.unpack_from("<d", body, 176)[0],
        "etag": text(192, 64),
    }


def npz(content: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(content)) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize(
    ("map_type", "direction", "alpha", "types"),
    [("float32", "undistort", 0.5, (5, 5)), ("fixed16", "distort", None, (11, 2))],
)
def test_bin_is_the_npz_tables_bit_exact_with_the_documented_header(
    client: TestClient, camera: str, map_type: str, direction: str, alpha: float | None,
    types: tuple[int, int],
) -> None:  # fmt: skip
    params = {"map_type": map_type, "direction": direction, "width": 320, "height": 240}
    if alpha is not None:
        params["alpha"] = alpha
    ref = client.get(f"/cameras/{camera}/maps", params=params)
    r = client.get(f"/cameras/{camera}/maps", params={**params, "format": "bin"})
    assert r.status_code == 200 and r.headers["content-type"] == BIN
    assert r.headers["vary"] == "Accept"
    body, want = r.content, npz(ref.content)
    h = documented_header(body)
    assert h["magic"] == b"UNDMAPS\0" and h["format_version"] == 1 and h["header_size"] == 256
    assert h["size"] == (320, 240) and h["cv_types"] == types
    assert h["profile_version"] == int(r.headers["x-profile-version"]) == 1
    assert h["etag"] == r.headers["etag"] != ref.headers["etag"]
    assert h["map_type"] == map_type and h["direction"] == direction
    assert (np.isnan(h["alpha"]) and alpha is None) or h["alpha"] == alpha
    assert h["roi"] == tuple(int(v) for v in want["roi"])
    np.testing.assert_array_equal(h["camera_matrix"], want["camera_matrix"])
    n1, n2 = want["map1"].nbytes, want["map2"].nbytes
    assert h["nbytes"] == (n1, n2) and len(body) == 256 + n1 + n2
    assert (
        body[256 : 256 + n1] == want["map1"].astype(want["map1"].dtype.newbyteorder("<")).tobytes()
    )
    assert body[256 + n1 :] == want["map2"].astype(want["map2"].dtype.newbyteorder("<")).tobytes()
    zeroed = body[:16] + bytes(4) + body[20:]
    assert zlib.crc32(zeroed) == h["crc32"]
    # and the module's reader gives the same arrays
    got = decode(body)
    np.testing.assert_array_equal(got.map1, want["map1"])
    np.testing.assert_array_equal(got.map2, want["map2"])
    assert got.map1.dtype == want["map1"].dtype and got.etag == h["etag"]


def test_bin_is_compact(client: TestClient, camera: str) -> None:
    """The header is all the format adds: 256 bytes, under 1% of a 160x120 float32 table."""
    r = client.get(f"/cameras/{camera}/maps", params={"width": 160, "height": 120, "format": "bin"})
    tables = 160 * 120 * 8
    assert len(r.content) == tables + 256 and 256 / tables < 0.01


def test_accept_chooses_bin_and_format_wins(client: TestClient, camera: str) -> None:
    url = f"/cameras/{camera}/maps"

    def kind(headers: dict[str, str], params: dict[str, str] | None = None) -> str:
        r = client.get(url, headers=headers, params=params or {})
        assert r.status_code == 200, r.text
        return "bin" if r.headers["content-type"] == BIN else "npz"

    assert kind({}) == "npz"
    assert kind({"Accept": "*/*"}) == "npz"
    assert kind({"Accept": "application/json"}) == "npz"  # names neither: the default
    assert kind({"Accept": BIN}) == "bin"
    assert kind({"Accept": f"application/octet-stream;q=0.5, {BIN}"}) == "bin"
    assert kind({"Accept": f"application/octet-stream, {BIN};q=0.5"}) == "npz"
    assert kind({"Accept": f"{BIN};q=0"}) == "npz"
    assert kind({"Accept": BIN}, {"format": "npz"}) == "npz"
    assert kind({}, {"format": "bin"}) == "bin"
    bad = client.get(url, params={"format": "xml"})
    assert bad.status_code == 422 and bad.json()["error"] == "invalid_input"


def test_each_representation_has_its_own_etag(client: TestClient, camera: str) -> None:
    url = f"/cameras/{camera}/maps"
    npz_tag = client.get(url).headers["etag"]
    bin_r = client.get(url, params={"format": "bin"})
    bin_tag = bin_r.headers["etag"]
    assert npz_tag != bin_tag
    assert (
        client.get(url, params={"format": "bin"}, headers={"If-None-Match": bin_tag}).status_code
        == 304
    )
    assert client.get(url, headers={"Accept": BIN, "If-None-Match": bin_tag}).status_code == 304
    # the other representation's tag never answers 304: the client would keep the wrong bytes
    assert (
        client.get(url, params={"format": "bin"}, headers={"If-None-Match": npz_tag}).status_code
        == 200
    )
    assert client.get(url, headers={"If-None-Match": bin_tag}).status_code == 200
    head = client.head(url, params={"format": "bin"})
    assert head.headers["content-length"] == str(len(bin_r.content)) and head.content == b""


def test_decode_refuses_torn_and_flipped_files(client: TestClient, camera: str) -> None:
    body = client.get(
        f"/cameras/{camera}/maps", params={"width": 64, "height": 48, "format": "bin"}
    ).content
    decode(body)
    for cut in (0, 100, 255, 256, len(body) - 1):
        with pytest.raises(MapsFormatError):
            decode(body[:cut])
    with pytest.raises(MapsFormatError, match="torn"):
        decode(body + b"\0")
    # one byte flipped anywhere (magic, sizes, matrix, ETag, reserved, map1, map2) is refused
    for at in (3, 20, 30, 80, 150, 186, 200, 256, 256 + 64 * 48 * 4, len(body) - 1):
        flipped = bytearray(body)
        flipped[at] ^= 0x01
        with pytest.raises(MapsFormatError):
            decode(bytes(flipped))


def test_docs_and_openapi_show_the_byte_table_of_the_module(client: TestClient) -> None:
    """docs/maps.md and the route's description hold the module's table (test_openapi.py
    keeps openapi.yaml equal to the app's schema)."""
    table = maps_format.byte_table()
    assert table in (ROOT / "docs" / "maps.md").read_text()
    described = client.get("/openapi.json").json()["paths"]["/cameras/{camera_id}/maps"]["get"]
    assert table in described["responses"]["200"]["description"]


def test_header_refuses_an_etag_that_does_not_fit() -> None:
    t = np.zeros((2, 2), np.float32)
    with pytest.raises(ValueError, match="ETag"):
        maps_format.header(t, t, np.eye(3), (0, 0, 2, 2), "float32", "undistort", None, 1, "x" * 65)
