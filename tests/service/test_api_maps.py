"""The HTTP API in-process (TestClient): maps, their ETags and cache, and their errors."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from calib.maps import TABLE_POOL, build_maps
from calib.models import make_model
from calib.profiles import Profile
from service.main import create_app
from tests.support import boards
from tests.support.lenses import covered_profile, field_angles, sentence_angles
from tests.support.service import (
    CAM,
    assert_error,
    make_settings,
    store_of,
)

# -- maps -----------------------------------------------------------------------------------


def load_npz(content: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(content)) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("map_type", ["float32", "fixed16"])
@pytest.mark.parametrize("direction", ["undistort", "distort"])
def test_maps_equal_build_maps(
    client: TestClient, camera: str, map_type: str, direction: str
) -> None:
    r = client.get(
        f"/cameras/{camera}/maps",
        params={"alpha": 0.5, "map_type": map_type, "direction": direction},
    )
    assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
    got = load_npz(r.content)
    want = build_maps(
        boards.K_TRUE,
        boards.LENS_TRUE,
        boards.SIZE,
        alpha=0.5,
        direction=direction,
        map_type=map_type,
    )  # type: ignore[arg-type]
    np.testing.assert_array_equal(got["map1"], want.map1)
    np.testing.assert_array_equal(got["map2"], want.map2)
    np.testing.assert_array_equal(got["camera_matrix"], want.camera_matrix)
    assert tuple(got["roi"]) == want.roi


def test_maps_say_the_field_the_calibration_corners_covered(
    client: TestClient, camera: str
) -> None:
    # the fixture's imported profile has no field angles; a simulated calibration's has
    r = client.get(f"/cameras/{camera}/maps")
    assert r.status_code == 200 and r.headers["x-covered-field"] == "not known"
    p = covered_profile()  # stored as a calibration stores it, with its quality figures
    store_of(client).add_profile_version(camera, p.to_json(), "calibration")
    for fmt in ("npz", "bin"):
        r = client.get(f"/cameras/{camera}/maps", params={"format": fmt})
        assert r.status_code == 200
        reached, at = sentence_angles(r.headers["x-covered-field"])
        want_reached, want_at = field_angles(p)  # from the lens's rays, independently
        assert abs(reached - want_reached) <= 0.15 and abs(at - want_at) <= 0.051


def test_maps_etag_and_304(client: TestClient, camera: str) -> None:
    r1 = client.get(f"/cameras/{camera}/maps")
    etag = r1.headers["etag"]
    assert r1.headers["x-profile-version"] == "1" and etag.startswith('"v1-')
    r2 = client.get(f"/cameras/{camera}/maps", headers={"If-None-Match": etag})
    assert r2.status_code == 304 and r2.content == b"" and r2.headers["etag"] == etag
    assert client.get(f"/cameras/{camera}/maps", params={"alpha": 1}).headers["etag"] != etag
    assert (
        client.get(f"/cameras/{camera}/maps", headers={"If-None-Match": '"other"'}).status_code
        == 200
    )
    # a new version changes the ETag of the same parameters
    client.put(
        f"/cameras/{camera}/profile",
        content=Profile(
            boards.K_TRUE, make_model("r2r4", {"k1": -0.1, "k2": 0.0}), boards.SIZE
        ).to_json(),
    )
    r3 = client.get(f"/cameras/{camera}/maps", headers={"If-None-Match": etag})
    assert r3.status_code == 200 and r3.headers["x-profile-version"] == "2"
    assert client.get(f"/cameras/{camera}/maps", params={"version": 1}).headers["etag"] == etag


def test_maps_cache_hit_costs_no_rebuild(client: TestClient, camera: str) -> None:
    maps = client.app.state.maps  # type: ignore[attr-defined]
    client.get(f"/cameras/{camera}/maps", params={"map_type": "fixed16"})
    misses = maps.cache.misses
    body = client.get(f"/cameras/{camera}/maps", params={"map_type": "fixed16"}).content
    assert maps.cache.misses == misses and maps.cache.hits >= 1
    assert body == client.get(f"/cameras/{camera}/maps", params={"map_type": "fixed16"}).content
    metrics = client.get("/metrics").text
    assert "undistort_maps_cache_hits_total 2.0" in metrics


def test_maps_cache_stays_under_its_byte_limit(tmp_path: Path) -> None:
    limit = 5 * 2**20  # one 640x480 float32 entry (~3.7 MB) fits, two do not
    with TestClient(create_app(make_settings(tmp_path, map_cache_bytes=limit))) as client:
        client.post("/cameras", json={"id": CAM})
        client.put(f"/cameras/{CAM}/profile", content=boards.true_profile().to_json())
        for alpha in (0.0, 0.5, 1.0):
            assert client.get(f"/cameras/{CAM}/maps", params={"alpha": alpha}).status_code == 200
        cache = client.app.state.maps.cache  # type: ignore[attr-defined]
        assert 0 < cache.size <= limit and len(cache) == 1


def test_table_pool_takes_its_limit_from_the_settings(tmp_path: Path) -> None:
    limit = TABLE_POOL.limit
    try:
        settings = make_settings(tmp_path, table_pool_bytes=3 * 2**20)
        with TestClient(create_app(settings)) as client:
            assert TABLE_POOL.limit == 3 * 2**20
            client.post("/cameras", json={"id": CAM})
            client.put(f"/cameras/{CAM}/profile", content=boards.true_profile().to_json())
            assert client.get(f"/cameras/{CAM}/maps").status_code == 200
            assert TABLE_POOL.held_bytes <= 3 * 2**20
            metrics = client.get("/metrics").text
            assert "undistort_table_pool_idle_bytes " in metrics
    finally:
        TABLE_POOL.limit = limit


def test_maps_of_another_size_scale_the_camera(client: TestClient, camera: str) -> None:
    got = load_npz(
        client.get(f"/cameras/{camera}/maps", params={"width": 320, "height": 240}).content
    )
    assert got["map1"].shape == (240, 320)
    # the centre of the half-size image samples the half-size principal point
    full = load_npz(client.get(f"/cameras/{camera}/maps").content)
    assert abs(float(got["map1"][120, 160]) - (float(full["map1"][240, 320]) + 0.5) / 2 + 0.5) < 0.6


@pytest.mark.parametrize(
    ("query", "status", "words"),
    [
        ({"alpha": 1.5}, 422, ["alpha"]),
        ({"alpha": -0.1}, 422, ["alpha"]),
        ({"alpha": "nan"}, 422, ["alpha"]),
        ({"direction": "sideways"}, 422, ["direction"]),
        ({"map_type": "int8"}, 422, ["map_type"]),
        ({"width": 0}, 422, ["width"]),
        ({"width": 30000, "height": 30000}, 422, ["limit"]),
        ({"version": 4}, 404, ["version 4"]),
    ],
)
def test_maps_bad_requests(
    client: TestClient,
    camera: str,
    unchanged: None,
    query: dict[str, Any],
    status: int,
    words: list[str],
) -> None:
    assert_error(
        client.get(f"/cameras/{camera}/maps", params=query),
        status,
        {404: "not_found", 422: "invalid_input"}[status],
        *words,
    )


def test_maps_of_unknown_or_uncalibrated_camera(client: TestClient) -> None:
    assert_error(client.get("/cameras/nope/maps"), 404, "not_found", "nope")
    client.post("/cameras", json={"id": "fresh"})
    assert_error(client.get("/cameras/fresh/maps"), 404, "not_found", "no profile")
    assert_error(client.get("/cameras/bad%2Fid/maps"), 404, "not_found")
