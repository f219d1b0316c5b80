"""The HTTP API in-process (TestClient): cameras, routing, health, metrics, auth and limits;
an unchanged store after every refused request. Profiles, maps, images and points are
in the test_api_*.py modules beside this one."""

from __future__ import annotations

import inspect
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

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
        doc, other = (boards.profile_variant(n).to_json() for n in (0, 1))
        assert client.put(f"/cameras/{CAM}/profile", content=doc).json()["version"] == 1
        assert client.put(f"/cameras/{CAM}/profile", content=other).json()["version"] == 2
        again = client.put(f"/cameras/{CAM}/profile", content=doc)  # one version per document
        assert (again.status_code, again.json()["version"]) == (200, 1)
        assert client.put(f"/cameras/{CAM}/profile", content=other).json()["version"] == 2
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
