"""The service protects itself (issue 12), checked on real ``undistort serve`` processes:
the JSON error body for every wrong input (bombs, nesting, types, nonsense profiles),
points and images in the maps' frame, map builds under a memory budget.
"""

from __future__ import annotations

import io
import json
import struct
import threading
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
import pytest

from tests.support import boards
from tests.support.hardening import (
    ADMIN,
    CAM,
    READ,
    WRITE,
    bearer,
    json_error,
)
from tests.support.server import Server, serving

# -- wrong answers and 500s: the JSON error body everywhere ------------------------------------


def _bmp_header(width: int, height: int) -> bytes:
    info = struct.pack("<IiiHHIIiiII", 40, width, height, 1, 24, 0, 0, 0, 0, 0, 0)
    return b"BM" + struct.pack("<IHHI", 0, 0, 0, 54) + info + b"\0" * 64


def _tiff_header(width: int, height: int) -> bytes:
    tags = [  # width, length, 8 bits, no compression, black is zero, one strip
        (256, 4, 1, width), (257, 4, 1, height), (258, 3, 1, 8), (259, 3, 1, 1), (262, 3, 1, 1),
        (273, 4, 1, 200), (278, 4, 1, height), (279, 4, 1, width * height),
    ]  # fmt: skip
    ifd = struct.pack("<H", len(tags)) + b"".join(struct.pack("<HHII", *t) for t in tags)
    return b"II*\0" + struct.pack("<I", 8) + ifd + struct.pack("<I", 0) + b"\0" * 64


def test_unbounded_versions_are_422(roles: Server) -> None:
    with roles.client(headers=bearer(ADMIN)) as http:
        for path in ("report", "maps", "profile"):
            for version in (str(10**20), str(2**31), "10^20", "-1"):
                r = http.get(f"/cameras/{CAM}/{path}", params={"version": version})
                json_error(r, 422, "invalid_input")
        r = http.post(f"/cameras/{CAM}/profile/activate", json={"version": 2**31})
        json_error(r, 422, "invalid_input")


@pytest.mark.parametrize(
    ("name", "data", "status"),
    [
        ("bmp", _bmp_header(50000, 50000), 413),
        ("tiff", _tiff_header(50000, 50000), 413),
        # a Radiance HDR header Pillow does not read: OpenCV's own decoder limit, in words
        ("hdr", b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 60000 +X 60000\n" + b"\0" * 64, 413),
        ("junk", b"\x00garbage" * 10, 422),
    ],
)
def test_image_bombs_and_junk_to_undistort(
    roles: Server, name: str, data: bytes, status: int
) -> None:
    with roles.client(headers=bearer(READ)) as http:
        r = http.post(
            f"/cameras/{CAM}/undistort", content=data, headers={"Content-Type": "image/x-any"}
        )
        detail = json_error(r, status, "too_large" if status == 413 else "invalid_input")
        if name in ("bmp", "tiff"):
            assert "50000x50000" in detail
        r = http.post(
            f"/cameras/{CAM}/calibrations",
            files=[("images", (f"a{i}.{name}", data, "image/x-any")) for i in range(3)],
            data={"pattern": "9x6", "square_size": "1"},
            headers=bearer(WRITE),
        )
        assert r.status_code in (413, 422) and r.json()["error"] in ("too_large", "invalid_input")
        assert "OpenCV(" not in r.json()["detail"] and ".cpp" not in r.json()["detail"]


def test_nested_documents_are_422_not_recursion_errors(roles: Server) -> None:
    with roles.client(headers=bearer(WRITE)) as http:
        for doc in (b"[" * 100_000 + b"]" * 100_000, b'{"a":' * 50_000 + b"1" + b"}" * 50_000):
            r = http.put(f"/cameras/{CAM}/profile", content=doc)
            json_error(r, 422, "invalid_input")
        yaml = (
            "%YAML:1.0\n" + "".join(" " * i + "a:\n" for i in range(3000)) + " " * 3000 + "b: 1\n"
        )
        r = http.put(
            f"/cameras/{CAM}/profile", content=yaml.encode(), params={"format": "opencv-yaml"}
        )
        assert r.status_code in (413, 422), r.text[:200]
        nested = "[" * 20_000 + "]" * 20_000
        r = http.put(
            f"/cameras/{CAM}/profile",
            content=f"a: {nested}\n".encode(),
            params={"format": "ros-yaml"},
        )
        json_error(r, 422, "invalid_input")


def test_strict_types(roles: Server) -> None:
    with roles.client(headers=bearer(WRITE)) as http:
        for version in (True, "1", 1.0):
            r = http.post(f"/cameras/{CAM}/profile/activate", json={"version": version})
            json_error(r, 422, "invalid_input")
        for pts in ([["1e2", "2"]], [[True, 2.0]], [[1.0, None]]):
            r = http.post(f"/cameras/{CAM}/undistort-points", json={"points": pts})
            json_error(r, 422, "invalid_input")
        r = http.post("/cameras", json={"id": 123})
        json_error(r, 422, "invalid_input")
        ok = http.post(f"/cameras/{CAM}/undistort-points", json={"points": [[100, 200]]})
        assert ok.status_code == 200  # an integer is a number


def test_control_characters_are_refused_at_the_door(roles: Server) -> None:
    with roles.client(headers=bearer(WRITE)) as http:
        r = http.post("/cameras", json={"id": "nul-cam", "description": "a\x00b"})
        json_error(r, 422, "invalid_input")
        r = http.post("/cameras", json={"id": "nul-cam", "description": "line 1\nline 2\tok"})
        assert r.status_code == 201
        r = http.post(
            "/cameras/nul-cam/calibrations",
            files={"points": ("a\x00b.json", b"{}", "application/json")},
        )
        json_error(r, 422, "invalid_input")


@pytest.mark.postgres
def test_postgres_nul_and_big_versions_are_4xx(tmp_path: Path, pg_url: str) -> None:
    with serving(tmp_path, {"UNDISTORT_DATABASE_URL": pg_url}) as server, server.client() as http:
        assert http.post("/cameras", json={"id": "pg-cam"}).status_code == 201
        json_error(
            http.post("/cameras", json={"id": "x", "description": "\x00"}), 422, "invalid_input"
        )
        for version in (str(2**31), str(10**20)):
            r = http.get("/cameras/pg-cam/report", params={"version": version})
            json_error(r, 422, "invalid_input")
        r = http.post(
            "/cameras/pg-cam/calibrations",
            files={"points": ("\x00.json", b"{}", "application/json")},
        )
        json_error(r, 422, "invalid_input")


def _profile_doc(**changes: Any) -> bytes:
    doc = json.loads(boards.true_profile().to_json())
    for key, value in changes.items():
        if key in ("alpha", "beta", "u0", "v0"):
            doc["intrinsics"][key] = value
        elif key in ("k1", "k2"):
            doc["params"][key] = value
        else:
            doc[key] = value
    return json.dumps(doc).encode()


@pytest.mark.parametrize(
    "changes",
    [
        {"image_size": [2**70, 480]},
        {"image_size": [40000, 40000]},
        {"alpha": 1e308},
        {"alpha": 1e-300, "beta": 1e-300},
        {"k1": 1e308},
        {"k2": -1e30},
        {"u0": 1e9},
    ],
    ids=["size-2^70", "size-40000", "focal-1e308", "focal-1e-300", "k1-1e308", "k2-huge", "u0"],
)
def test_nonsense_profiles_are_refused_at_import(roles: Server, changes: dict[str, Any]) -> None:
    with roles.client(headers=bearer(WRITE)) as http:
        before = http.get(f"/cameras/{CAM}/profile/versions").json()
        r = http.put(f"/cameras/{CAM}/profile", content=_profile_doc(**changes))
        json_error(r, 422, "invalid_input")
        assert http.get(f"/cameras/{CAM}/profile/versions").json() == before


def test_unknown_piecewise_sizes_are_refused_before_a_job(roles: Server) -> None:
    with roles.client(headers=bearer(WRITE)) as http:
        r = http.post(
            f"/cameras/{CAM}/calibrations",
            files={"points": ("p.json", b"{}", "application/json")},
            data={"model": "piecewise-99999"},
        )
        json_error(r, 422, "invalid_input")
        assert http.get(f"/cameras/{CAM}/calibrations").json() == []


def test_lists_are_paginated_without_heavy_arrays(tmp_path: Path) -> None:
    with serving(tmp_path, {}) as server, server.client() as http:
        for i in range(5):
            assert http.post("/cameras", json={"id": f"cam-{i}"}).status_code == 201
        first = http.get("/cameras", params={"limit": 2})
        assert [c["id"] for c in first.json()] == ["cam-0", "cam-1"]
        assert first.headers["link"] == '</cameras?limit=2&offset=2>; rel="next"'
        rest = http.get("/cameras", params={"limit": 10, "offset": 4})
        assert [c["id"] for c in rest.json()] == ["cam-4"] and "link" not in rest.headers
        json_error(http.get("/cameras", params={"limit": 10**6}), 422, "invalid_input")
        for n in range(3):
            doc = boards.profile_variant(n).to_json()
            assert http.put("/cameras/cam-0/profile", content=doc).status_code == 201
        page = http.get("/cameras/cam-0/profile/versions", params={"limit": 2, "offset": 1})
        assert [v["version"] for v in page.json()] == [2, 3]
        points = json.dumps({"format": 1, "image_size": [640, 480], "views": []}).encode()
        r = http.post(
            "/cameras/cam-0/calibrations",
            files={"points": ("p.json", points, "application/json")},
        )
        listed = http.get("/cameras/cam-0/calibrations").json()
        if r.status_code == 202:  # the listing holds the state, never the result
            assert listed and all("result" not in j and "detections" not in j for j in listed)


# -- points and images in the maps' frame ------------------------------------------------------


def test_points_in_the_frame_of_the_maps(roles: Server) -> None:
    """A distorted pixel, undistorted with the maps' parameters, lands where the map's
    entry points back to it (map1 at the undistorted pixel is the distorted pixel)."""
    with roles.client(headers=bearer(READ)) as http:
        for params in ({}, {"alpha": 0}, {"alpha": 1}, {"alpha": 0.5, "width": 320, "height": 240}):
            r = http.get(f"/cameras/{CAM}/maps", params=params)
            with np.load(io.BytesIO(r.content)) as z:  # float32: map1 holds x, map2 y
                map1, map2, P = z["map1"], z["map2"], z["camera_matrix"]
            w, h = map1.shape[1], map1.shape[0]
            raw_px = [[0.2 * w, 0.25 * h], [0.5 * w, 0.5 * h], [0.8 * w, 0.7 * h]]
            out = http.post(
                f"/cameras/{CAM}/undistort-points", params=params, json={"points": raw_px}
            )
            body = out.json()
            assert out.status_code == 200 and body["image_size"] == [w, h], body
            np.testing.assert_allclose(body["camera_matrix"], P, rtol=1e-12)
            for (u, v), (su, sv) in zip(body["points"], raw_px, strict=True):
                iu, iv = round(u), round(v)
                # the map is sampled at the nearest integer pixel: within about a pixel
                np.testing.assert_allclose([map1[iv, iu], map2[iv, iu]], [su, sv], atol=1.5)
            back = http.post(
                f"/cameras/{CAM}/distort-points", params=params, json={"points": body["points"]}
            ).json()
            np.testing.assert_allclose(back["points"], raw_px, atol=1e-6)
        # an explicit camera matrix is used as given; with alpha too it is refused
        K = [[400.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]]
        r = http.post(
            f"/cameras/{CAM}/undistort-points", json={"points": [[10.0, 10.0]], "camera_matrix": K}
        )
        assert r.json()["camera_matrix"] == K
        r = http.post(
            f"/cameras/{CAM}/undistort-points",
            params={"alpha": 0},
            json={"points": [[1.0, 1.0]], "camera_matrix": K},
        )
        json_error(r, 422, "invalid_input")


def test_corrected_image_says_its_camera_matrix_and_roi(roles: Server) -> None:
    _, png = cv2.imencode(".png", boards.board_image(1))
    with roles.client(headers=bearer(READ)) as http:
        for alpha in (0.0, 1.0):
            r = http.post(
                f"/cameras/{CAM}/undistort",
                params={"alpha": alpha},
                content=png.tobytes(),
                headers={"Content-Type": "image/png"},
            )
            assert r.status_code == 200, r.text[:200]
            maps = http.get(f"/cameras/{CAM}/maps", params={"alpha": alpha})
            with np.load(io.BytesIO(maps.content)) as z:
                np.testing.assert_array_equal(
                    json.loads(r.headers["x-camera-matrix"]), z["camera_matrix"]
                )
                assert json.loads(r.headers["x-roi"]) == z["roi"].tolist()


# -- map builds under a memory budget -----------------------------------------------------------


def test_map_builds_share_a_memory_budget(tmp_path: Path) -> None:
    """Every build alone (a budget of one byte, no queue): concurrent distinct maps are
    served or told to retry with 503 + Retry-After, never all built at once; 8192x8192
    is over the default size limit."""
    env = {
        "UNDISTORT_MAP_BUILD_BYTES": "1",
        "UNDISTORT_MAP_BUILD_QUEUE": "0",
        "UNDISTORT_MAP_BUILD_WAIT_SECONDS": "0",
    }
    with serving(tmp_path, env) as server:
        with server.client() as http:
            assert http.post("/cameras", json={"id": CAM}).status_code == 201
            doc = boards.true_profile().to_json()
            assert http.put(f"/cameras/{CAM}/profile", content=doc).status_code == 201
            r = http.get(f"/cameras/{CAM}/maps", params={"width": 8192, "height": 8192})
            assert "over the limit" in json_error(r, 422, "invalid_input")
        answers: list[httpx.Response] = []

        def fetch(width: int) -> None:
            with server.client() as http:
                answers.append(
                    http.get(f"/cameras/{CAM}/maps", params={"width": width, "height": 1500})
                )

        threads = [threading.Thread(target=fetch, args=(1500 + i,)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        statuses = sorted(r.status_code for r in answers)
        assert len(statuses) == 4 and set(statuses) <= {200, 503} and statuses[0] == 200, statuses
        for r in answers:
            if r.status_code == 503:
                assert r.headers["retry-after"] == "1" and "budget" in r.json()["detail"]
