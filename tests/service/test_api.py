"""The HTTP API in-process (TestClient): every route, its errors, and an unchanged store after them."""

from __future__ import annotations

import inspect
import io
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml
from fastapi.testclient import TestClient

from calib.maps import build_maps
from calib.models import make_model
from calib.pool import TABLE_POOL
from calib.profile import Profile
from service.deps import get_jobs, get_maps, get_metrics, get_settings, get_store
from service.main import create_app
from service.middleware import Gate
from service.routing import ROUTE_MEMO_PATH, route_path
from service.store import Store
from tests.support import boards
from tests.support.server import free_port
from tests.support.service import (
    CAM,
    assert_error,
    make_settings,
    png,
    png_header,
    raw_view,
    snapshot,
    store_of,
)

# -- cameras ---------------------------------------------------------------------------


def test_camera_crud(client: TestClient) -> None:
    r = client.post("/cameras", json={"id": CAM, "description": "left"})
    assert r.status_code == 201 and r.headers["location"] == f"/cameras/{CAM}"
    assert r.json()["id"] == CAM and r.json()["active_version"] is None
    assert [c["id"] for c in client.get("/cameras").json()] == [CAM]
    assert client.get(f"/cameras/{CAM}").json()["description"] == "left"
    assert client.delete(f"/cameras/{CAM}").status_code == 204
    assert_error(client.get(f"/cameras/{CAM}"), 404, "not_found", CAM)
    assert_error(client.delete(f"/cameras/{CAM}"), 404, "not_found")


@pytest.mark.parametrize(
    "body",
    [
        {"id": "a/b"},
        {"id": "../etc"},
        {"id": "x" * 65},
        {"id": ""},
        {"id": "sp ace"},
        {"description": "no id"},
        {"id": "ok", "extra": 1},
        {"id": 5},
    ],
)
def test_rejects_bad_camera(client: TestClient, unchanged: None, body: dict[str, Any]) -> None:
    assert_error(client.post("/cameras", json=body), 422, "invalid_input")


def test_duplicate_camera_conflicts(client: TestClient) -> None:
    client.post("/cameras", json={"id": CAM})
    before = snapshot(store_of(client))
    assert_error(client.post("/cameras", json={"id": CAM}), 409, "conflict", CAM)
    assert snapshot(store_of(client)) == before


def test_unknown_route_and_method_are_json(client: TestClient) -> None:
    assert_error(client.get("/nowhere"), 404, "not_found")
    assert_error(client.patch("/cameras"), 405, "method_not_allowed")
    assert_error(
        client.post("/cameras", content=b"{not json", headers={"content-type": "application/json"}),
        422,
        "invalid_input",
    )


def _gate(app: Any) -> Gate:
    layer = app.middleware_stack or app.build_middleware_stack()
    while not isinstance(layer, Gate):
        layer = layer.app
    return layer


def test_the_gate_remembers_each_paths_route_as_the_routes_answer_it(client: TestClient) -> None:
    """The Gate's remembered route of a path (it runs before auth on every request) is
    what looking the path up in the routes gives (the independent answer), for every
    route template with its parameters filled in, every method, unknown paths and a
    root path; a path over ROUTE_MEMO_PATH characters is looked up and not remembered."""
    gate = _gate(client.app)
    paths = [
        r.path.replace("{camera_id}", "cam-7").replace("{", "x").replace("}", "")
        for r in gate.routes
    ]
    paths += ["/nowhere", "/cameras/cam-7/nowhere", "/cameras/", "/", "/cameras/a/b/c/maps"]
    for root_path, prefix in (("", ""), ("", "/api"), ("/api", "/api")):
        for path in paths:
            for method in ("GET", "HEAD", "POST", "PUT", "DELETE", "PATCH"):
                scope = {
                    "type": "http",
                    "method": method,
                    "path": prefix + path,
                    "root_path": root_path,
                }
                for _ in range(2):  # the second time from memory
                    assert gate.route_of(scope) == route_path(gate.routes, scope), (method, path)
    info = gate.remembered_route.cache_info()
    assert info.hits >= info.misses > 0
    long_path = "/cameras/" + "c" * ROUTE_MEMO_PATH + "/maps"
    scope = {"type": "http", "method": "GET", "path": long_path, "root_path": ""}
    assert gate.route_of(scope) == ("/cameras/{camera_id}/maps", True)
    assert gate.remembered_route.cache_info().currsize == info.currsize


@pytest.mark.parametrize("getter", [get_settings, get_store, get_jobs, get_maps, get_metrics])
def test_app_state_dependencies_do_not_take_a_thread(getter: Any) -> None:
    """FastAPI runs a plain-def dependency in its thread pool: two thread hand-offs per
    dependency per request, about 0.2 ms each here (docs/benchmarks.md), for reading an
    attribute. The app-state getters are coroutines so they run on the event loop."""
    assert inspect.iscoroutinefunction(getter)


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
    for fmt in ("opencv-yaml", "ros-yaml"):
        text = client.get(
            f"/cameras/{camera}/profile", params={"format": fmt, "version": 1}
        ).content
        r = client.put(f"/cameras/{camera}/profile", content=text)
        assert r.status_code == 201, r.text
        got = Profile.from_json(client.get(f"/cameras/{camera}/profile").content)
        assert (got.intrinsics, got.model.to_dict(), got.image_size) == (
            boards.K_TRUE,
            boards.LENS_TRUE.to_dict(),
            boards.SIZE,
        )
    assert client.get(f"/cameras/{camera}").json()["active_version"] == 3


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
        )
    assert (
        client.get(
            f"/cameras/{camera}/profile", params={"format": "opencv-yaml", "version": 1}
        ).status_code
        == 200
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
            {
                "content": b"distortion_model: equidistant\ncamera_matrix: {}\ndistortion_coefficients: {}"
            },
            422,
            ["equidistant"],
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
        assert 0 < cache.bytes <= limit and len(cache) == 1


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
        (
            png(np.zeros((100, 100), np.uint8)),
            {"content-type": "image/png"},
            422,
            "invalid_input",
            ["100x100", "640x480"],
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


# -- health, metrics, auth, limits -----------------------------------------------------------


def test_health_ready_metrics(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/readyz").json() == {"status": "ready", "warnings": []}
    client.get("/cameras")
    text = client.get("/metrics").text
    assert 'undistort_http_requests_total{method="GET",route="/cameras",status="200"} 1.0' in text
    assert "undistort_http_request_seconds_bucket" in text


def test_database_down_is_503(tmp_path: Path) -> None:
    app = create_app(make_settings(tmp_path))
    with TestClient(app) as client:
        real = app.state.store
        port = free_port()  # nothing listens there
        app.state.store = Store(
            f"postgresql+psycopg://postgres@127.0.0.1:{port}/test?connect_timeout=2"
        )
        try:
            assert_error(client.get("/readyz"), 503, "unavailable", "database")
            assert_error(client.get("/cameras"), 503, "unavailable", "database")
            assert_error(client.post("/cameras", json={"id": CAM}), 503, "unavailable")
        finally:
            app.state.store.close()
            app.state.store = real
        assert client.get("/readyz").status_code == 200


def test_tokens_guard_writes(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, api_tokens="s3cret, other")
    with TestClient(create_app(settings)) as client:
        before = snapshot(store_of(client))
        r = client.post("/cameras", json={"id": CAM})
        assert_error(r, 401, "unauthorized", "Bearer")
        assert r.headers["www-authenticate"] == "Bearer"
        assert_error(
            client.post("/cameras", json={"id": CAM}, headers={"Authorization": "Bearer wrong"}),
            403,
            "forbidden",
        )
        assert_error(
            client.post("/cameras", json={"id": CAM}, headers={"Authorization": "Basic czNjcmV0"}),
            401,
            "unauthorized",
        )
        assert snapshot(store_of(client)) == before
        assert (
            client.post(
                "/cameras", json={"id": CAM}, headers={"Authorization": "Bearer other"}
            ).status_code
            == 201
        )
        assert client.get("/cameras").status_code == 200  # reads stay open
        assert_error(client.delete(f"/cameras/{CAM}"), 401, "unauthorized")


def test_read_tokens_guard_reads(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, api_tokens="writer", read_tokens="reader")
    with TestClient(create_app(settings)) as client:
        assert_error(client.get("/cameras"), 401, "unauthorized")
        assert_error(
            client.get("/cameras", headers={"Authorization": "Bearer nope"}), 403, "forbidden"
        )
        assert client.get("/cameras", headers={"Authorization": "Bearer reader"}).status_code == 200
        assert client.get("/cameras", headers={"Authorization": "Bearer writer"}).status_code == 200
        assert_error(
            client.post("/cameras", json={"id": "x"}, headers={"Authorization": "Bearer reader"}),
            403,
            "forbidden",
        )
        assert (
            client.get("/healthz").status_code == 200 and client.get("/metrics").status_code == 200
        )


def test_upload_limit_is_enforced_while_streaming(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, max_upload_bytes=1000, max_document_bytes=1000)
    with TestClient(create_app(settings)) as client:
        client.post("/cameras", json={"id": CAM})
        before = snapshot(store_of(client))
        big = b"x" * 5000
        assert_error(client.put(f"/cameras/{CAM}/profile", content=big), 413, "too_large", "1000")

        def chunks() -> Iterator[bytes]:  # no Content-Length: counted as it arrives
            for _ in range(10):
                yield b"y" * 500

        assert_error(client.put(f"/cameras/{CAM}/profile", content=chunks()), 413, "too_large")
        r = client.post(
            f"/cameras/{CAM}/calibrations",
            files=[("images", ("a.png", big, "image/png"))],
            data={"pattern": "9x6", "square_size": "1"},
        )
        assert_error(r, 413, "too_large")
        assert snapshot(store_of(client)) == before


def test_cors_is_off_unless_configured(client: TestClient, tmp_path: Path) -> None:
    pre = {"Origin": "http://example.test", "Access-Control-Request-Method": "GET"}
    assert "access-control-allow-origin" not in client.options("/cameras", headers=pre).headers
    with TestClient(create_app(make_settings(tmp_path, cors_origins="http://example.test"))) as c:
        r = c.options("/cameras", headers=pre)
        assert r.headers["access-control-allow-origin"] == "http://example.test"


@pytest.mark.postgres
def test_the_same_api_on_postgres(tmp_path: Path, pg_url: str) -> None:
    with TestClient(create_app(make_settings(tmp_path, pg_url))) as client:
        assert (
            client.post("/cameras", json={"id": CAM, "description": "x" * 1000}).status_code == 201
        )
        assert_error(client.post("/cameras", json={"id": CAM}), 409, "conflict")
        doc = boards.true_profile().to_json()
        assert client.put(f"/cameras/{CAM}/profile", content=doc).json()["version"] == 1
        assert client.put(f"/cameras/{CAM}/profile", content=doc).json()["version"] == 2
        assert (
            client.post(f"/cameras/{CAM}/profile/activate", json={"version": 1}).status_code == 200
        )
        r = client.get(f"/cameras/{CAM}/maps", params={"map_type": "fixed16"})
        assert r.status_code == 200 and r.headers["x-profile-version"] == "1"
        assert_error(client.get(f"/cameras/{CAM}/maps", params={"version": 3}), 404, "not_found")
        pts = client.post(f"/cameras/{CAM}/undistort-points", json={"points": [[1.0, 2.0]]})
        assert pts.json()["valid"] == [True]
        assert client.delete(f"/cameras/{CAM}").status_code == 204
        assert client.get("/cameras").json() == []
