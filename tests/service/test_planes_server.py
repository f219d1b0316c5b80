"""Measurement planes on a real ``undistort serve`` whose every process has a 2.5 GiB
address space (as tests/service/test_untrusted.py): the Python client's plane calls, and
requests the wrong way round (a region that would be gigabytes of maps, the same plane
created at once by several clients, nested and oversized fields). Each of those is a 4xx
in the one error shape, and the server lives.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import httpx
import numpy as np
import pytest

from calib.targets.pointsfile import points_file
from service.client import UndistortClient, UndistortError
from tests.support import boards
from tests.support.hardening import json_error
from tests.support.server import Server, serving

#: Each server process's address space (as tests/service/test_untrusted.py).
ADDRESS_SPACE = 5 * 2**29
CAM = "planes"


def _view(noise_seed: int = 5) -> bytes:
    cam = boards.camera()
    v = cam.views(0.2, np.random.default_rng(noise_seed))[0]
    return (
        points_file(cam.image_size, cam.object_points, [(v.name, v.image_points)])
        .to_json()
        .encode()
    )


def _create(http: httpx.Client, name: str = "belt", body: bytes | None = None, **form: str) -> Any:
    return http.post(
        f"/cameras/{CAM}/planes",
        files={"points": ("p.json", _view() if body is None else body, "application/json")},
        data={"name": name, **form},
    )


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serving(tmp_path_factory.mktemp("planes"), {}, address_space=ADDRESS_SPACE) as s:
        with s.client() as http:
            assert http.post("/cameras", json={"id": CAM}).status_code == 201
            doc = boards.fitted_profile().to_json()
            assert http.put(f"/cameras/{CAM}/profile", content=doc).status_code == 201
            assert _create(http).status_code == 201
        yield s


@pytest.fixture
def http(server: Server) -> Iterator[httpx.Client]:
    with server.client() as client:
        yield client


@pytest.mark.parametrize(
    ("scale", "region"),
    [
        ("0.0001", "0,0,1000,1000"),  # 10^14 pixels
        ("1e-300", "0,0,1,1"),  # an overflowing size
        ("1", "0,0,40000,1"),  # one side past what cv2.remap takes
    ],
)
def test_a_map_over_the_bound_is_413_before_it_is_built(
    http: httpx.Client, scale: str, region: str
) -> None:
    url = f"/cameras/{CAM}/planes/belt"
    r = http.get(f"{url}/maps", params={"mm_per_pixel": scale, "region": region})
    assert "limit" in json_error(r, 413, "too_large")
    r = http.post(
        f"{url}/image", params={"mm_per_pixel": scale, "region": region}, content=b"\x89PNG"
    )
    assert "UNDISTORT_MAX_MAP_PIXELS" in json_error(r, 413, "too_large")


def test_the_same_plane_created_at_once_is_one_plane(server: Server) -> None:
    def create(seed: int) -> int:
        with server.client() as http:
            return int(_create(http, "twice", _view(seed)).status_code)

    with ThreadPoolExecutor(4) as pool:
        codes = sorted(pool.map(create, range(4)))
    assert codes == [200, 200, 200, 201], codes
    with server.client() as http:
        names = [p["name"] for p in http.get(f"/cameras/{CAM}/planes").json()]
    assert names.count("twice") == 1


def test_nested_and_oversized_fields_are_422(http: httpx.Client) -> None:
    for name in ("x" * 10_000, "a/b", "a\x00b", "<script>"):
        json_error(_create(http, name), 422, "invalid_input")
    for thickness in ("1e400", "-0.5", "[1]"):
        json_error(_create(http, "t", thickness=thickness), 422, "invalid_input")
    deep = b'{"image_size": [640, 480], "views": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"
    json_error(_create(http, "deep", deep), 422, "invalid_input")
    points = f"/cameras/{CAM}/planes/belt/points"
    nested: Any = [1.0, 2.0]
    for _ in range(50):
        nested = [nested]
    for body in (
        {"points": nested},
        {"points": [[1e400, 1.0]]},
        {"points": [[1.0, 2.0]], "direction": {"x": 1}},
        {"points": [[1.0, 2.0]], "sigma": "yes"},
    ):
        text = json.dumps(body).replace("Infinity", "1e400")
        json_error(http.post(points, content=text), 422, "invalid_input")
    deep_json = "[" * 100_000 + "]" * 100_000
    json_error(http.post(points, content=f'{{"points": {deep_json}}}'), 422, "invalid_input")
    names = {p["name"] for p in http.get(f"/cameras/{CAM}/planes").json()}
    assert "belt" in names and not names & {"t", "deep", "a/b", "<script>"}


def test_the_client_does_what_the_routes_do(server: Server, tmp_path: Any) -> None:
    png = boards.board_pngs(1)[0][1]
    with UndistortClient(server.url) as client, server.client() as http:
        made = client.create_plane(
            CAM, "client", ("b.png", png), "9x6", 1.0, thickness=0.5, max_rms_px=1.0
        )
        assert made["name"] == "client" and made["thickness"] == 0.5
        assert made["input_kind"] == "images" and made["max_rms_px"] == 1.0
        assert client.plane(CAM, "client") == http.get(f"/cameras/{CAM}/planes/client").json()
        assert "client" in [p["name"] for p in client.planes(CAM)]
        pixels = boards.camera().project()[0][:5]
        mm, sigma, valid = client.plane_points(CAM, "client", pixels)
        body = http.post(
            f"/cameras/{CAM}/planes/client/points", json={"points": pixels.tolist()}
        ).json()
        np.testing.assert_array_equal(mm, body["points"])
        assert sigma is not None and valid.all()
        np.testing.assert_array_equal(sigma, body["sigma"])
        back, none, _ = client.plane_points(CAM, "client", mm, "distort", sigma=False)
        assert none is None and np.abs(back - pixels).max() < 1e-6
        map1, map2 = client.plane_maps(CAM, "client", 0.05, (-1, -1, 9, 6))
        assert map1.shape == map2.shape == (140, 200) and map1.dtype == np.float32
        top = client.plane_image(CAM, "client", png, 0.05, (-1, -1, 9, 6))
        assert top[:4] == b"\x89PNG"
        client.delete_plane(CAM, "client")
        with pytest.raises(UndistortError) as missing:
            client.plane(CAM, "client")
        assert missing.value.status == 404 and "client" in missing.value.detail


def test_the_server_lived_within_its_address_space(server: Server) -> None:
    assert server.proc.poll() is None
    assert "MemoryError" not in server.log.read_text()
