"""The service protects itself (issue 12), checked on real ``undistort serve`` processes:
roles and tokens, authentication before the body, the web login, body limits and
timeouts, slow clients, the JSON error body on every route, HEAD / 405 / redirects.
"""

from __future__ import annotations

import io
import json
import socket
import struct
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import cv2
import httpx
import numpy as np
import pytest

from tests.support import boards
from tests.support.server import Server, start_server, wait_for

READ, WRITE, ADMIN = "read-tok-1", "write-tok-2", "admin-tok-3"
CAM = "hard-cam"


def bearer(token: str | None) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"} if token else {}


@pytest.fixture(scope="module")
def roles(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A server with a token list per role and a camera with a profile."""
    env = {
        "UNDISTORT_READ_TOKENS": READ,
        "UNDISTORT_WRITE_TOKENS": WRITE,
        "UNDISTORT_ADMIN_TOKENS": ADMIN,
        "UNDISTORT_JOB_WORKERS": "1",
        "UNDISTORT_BODY_IDLE_SECONDS": "2",
    }
    server = start_server(tmp_path_factory.mktemp("roles"), env)
    try:
        with server.client(headers=bearer(ADMIN)) as http:
            assert http.post("/cameras", json={"id": CAM}).status_code == 201
            doc = boards.true_profile().to_json()
            assert http.put(f"/cameras/{CAM}/profile", content=doc).status_code == 201
        yield server
    finally:
        server.stop()


def raw(server: Server, head: bytes, wait: float = 10.0) -> tuple[int, bytes, float]:
    """Send ``head`` (request line and headers, maybe a body start) on a fresh socket;
    the status, the bytes answered and the seconds it took."""
    parts = urlsplit(server.url)
    start = time.monotonic()
    with socket.create_connection((parts.hostname, parts.port), timeout=wait) as sock:
        sock.sendall(head)
        data = _answer_of(sock, whole=lambda d: len(d.partition(b"\r\n\r\n")[2]) >= 10)
    status = int(data.split(b" ", 2)[1]) if data.startswith(b"HTTP/1.1 ") else 0
    return status, data, time.monotonic() - start


def _answer_of(sock: socket.socket, whole: Any = lambda data: False) -> bytes:
    """What the server sends until it closes (or ``whole(data)`` says it is enough)."""
    data = b""
    while not whole(data):
        try:
            chunk = sock.recv(65536)
        except (TimeoutError, ConnectionResetError):
            break
        if not chunk:
            break
        data += chunk
    return data


def request_head(method: str, path: str, headers: dict[str, str]) -> bytes:
    lines = [
        f"{method} {path} HTTP/1.1",
        "Host: 127.0.0.1",
        *(f"{k}: {v}" for k, v in headers.items()),
    ]
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


# -- roles ----------------------------------------------------------------------------------

#: (role needed, method, path, body) for one request of each kind of route.
CALLS: list[tuple[str, str, str, dict[str, Any]]] = [
    ("read", "GET", "/cameras", {}),
    ("read", "GET", f"/cameras/{CAM}/profile", {}),
    ("read", "GET", f"/cameras/{CAM}/maps?width=64&height=48", {}),
    ("read", "GET", f"/cameras/{CAM}/report", {}),
    ("read", "POST", f"/cameras/{CAM}/undistort-points", {"json": {"points": [[1.0, 2.0]]}}),
    ("read", "POST", f"/cameras/{CAM}/distort-points", {"json": {"points": [[1.0, 2.0]]}}),
    ("read", "POST", f"/cameras/{CAM}/undistort", {"content": b"not an image"}),
    ("read", "GET", "/docs", {}),
    ("read", "GET", "/openapi.json", {}),
    ("read", "GET", "/ui/cameras/" + CAM, {}),
    ("write", "POST", "/cameras", {"json": {"id": "{who}-cam"}}),
    ("write", "POST", f"/cameras/{CAM}/profile/activate", {"json": {"version": 1}}),
    ("write", "PUT", f"/cameras/{CAM}/profile", {"content": b"{broken"}),
    ("admin", "DELETE", "/cameras/{who}-victim", {}),
    ("open", "GET", "/healthz", {}),
    ("open", "GET", "/readyz", {}),
    ("open", "GET", "/metrics", {}),
]
LEVEL = {"open": 0, "read": 1, "write": 2, "admin": 3}
HOLDERS = {None: -1, "wrong-token": -1, READ: 1, WRITE: 2, ADMIN: 3}


@pytest.mark.parametrize("token", list(HOLDERS), ids=["none", "wrong", "read", "write", "admin"])
def test_role_matrix(roles: Server, token: str | None) -> None:
    """Each role's token does what its role allows and is refused (401/403) beyond it."""
    who = {None: "none", "wrong-token": "wrong", READ: "r", WRITE: "w", ADMIN: "a"}[token]
    with roles.client(headers=bearer(ADMIN)) as admin:
        assert admin.post("/cameras", json={"id": f"{who}-victim"}).status_code == 201
    with roles.client(headers=bearer(token), follow_redirects=False) as http:
        for need, method, path, kw in CALLS:
            kw = json.loads(json.dumps(kw).replace("{who}", who)) if "json" in kw else kw
            r = http.request(method, path.replace("{who}", who), **kw)
            allowed = LEVEL[need] == 0 or HOLDERS[token] >= LEVEL[need]
            where = (who, need, method, path, r.status_code, r.text[:200])
            if allowed:
                assert r.status_code not in (401, 403) and r.status_code < 500, where
            elif token is None and path.startswith("/ui/"):
                assert r.status_code == 303 and r.headers["location"].startswith("/login?"), where
            else:
                assert r.status_code == (401 if token is None else 403), where
                assert r.json()["error"] in ("unauthorized", "forbidden"), where
                if token is None:
                    assert r.headers["www-authenticate"] == "Bearer"


def test_api_tokens_are_write_tokens_and_admins_without_admin_tokens(tmp_path: Path) -> None:
    """UNDISTORT_API_TOKENS (the former name) still guards every change, DELETE included,
    and reads stay open while no read tokens are set."""
    server = start_server(tmp_path, {"UNDISTORT_API_TOKENS": "legacy"})
    try:
        with server.client() as http:
            assert http.post("/cameras", json={"id": "c1"}).status_code == 401
            assert (
                http.post("/cameras", json={"id": "c1"}, headers=bearer("legacy")).status_code
                == 201
            )
            assert http.get("/cameras").status_code == 200
            assert http.delete("/cameras/c1").status_code == 401
            assert http.delete("/cameras/c1", headers=bearer("legacy")).status_code == 204
            assert http.get("/readyz").json()["warnings"] == []
    finally:
        server.stop()


def test_only_read_tokens_warns_at_start_and_in_readyz(tmp_path: Path) -> None:
    server = start_server(tmp_path, {"UNDISTORT_READ_TOKENS": "reader"})
    try:
        with server.client() as http:
            warnings = http.get("/readyz").json()["warnings"]
        assert warnings and "anyone may create" in warnings[0]
        assert "INSECURE CONFIGURATION" in server.log.read_text()
    finally:
        server.stop()


# -- authentication before the body -----------------------------------------------------------


@pytest.mark.parametrize(
    "path", [f"/cameras/{CAM}/undistort-points", f"/cameras/{CAM}/calibrations", "/cameras"]
)
def test_unauthenticated_big_body_is_refused_before_it_is_sent(roles: Server, path: str) -> None:
    """A 40 MB body announced without a token: 401 at once, not one body byte read."""
    head = request_head(
        "POST", path, {"Content-Type": "application/json", "Content-Length": str(40 * 2**20)}
    )
    status, data, seconds = raw(roles, head)
    assert status == 401, data[:300]
    assert b'"unauthorized"' in data and b"connection: close" in data.lower()
    assert seconds < 5, seconds  # answered without waiting for the body (it never comes)


def test_json_bodies_have_limits_far_below_the_upload_limit(roles: Server) -> None:
    with roles.client(headers=bearer(ADMIN)) as http:
        big = {"id": "x", "description": "d" * 100_000}  # 100 kB over the 64 KiB JSON limit
        r = http.post("/cameras", json=big)
        assert r.status_code == 413 and r.json()["error"] == "too_large", r.text
        assert str(64 * 1024) in r.json()["detail"]
        pts = {"points": [[1.5, 2.5]] * 1_000_000}  # 10 MB, over the 8 MiB points limit
        r = http.post(f"/cameras/{CAM}/undistort-points", json=pts)
        assert r.status_code == 413 and r.json()["error"] == "too_large", r.text[:200]


def test_slow_body_times_out_with_408(roles: Server) -> None:
    """A body that stops arriving (here after 10 of 100 bytes) is answered 408 after the
    idle limit (2 s on this server), not kept open."""
    head = request_head(
        "POST",
        f"/cameras/{CAM}/profile/activate",
        {**bearer(WRITE), "Content-Type": "application/json", "Content-Length": "100"},
    )
    status, data, seconds = raw(roles, head + b'{"version"', wait=20)
    assert status == 408, data[:300]
    assert b'"timeout"' in data
    assert 1.5 < seconds < 10, seconds


# -- the web login --------------------------------------------------------------------------


def test_web_login_cookie_and_csrf(roles: Server) -> None:
    with roles.client(follow_redirects=False) as http:
        r = http.get("/")
        assert r.status_code == 303 and r.headers["location"] == "/login?next=%2F"
        assert "<form" in http.get("/login").text
        bad = http.post("/login", data={"token": "nope", "next": "/"})
        assert bad.status_code == 303 and "error=1" in bad.headers["location"]
        assert "undistort_token" not in http.cookies
        # a login from another site's page is refused (Origin names another host)
        evil = http.post(
            "/login", data={"token": WRITE, "next": "/"}, headers={"Origin": "http://evil.test"}
        )
        assert "error=1" in evil.headers["location"] and "undistort_token" not in http.cookies
        ok = http.post("/login", data={"token": WRITE, "next": "//evil.test/x"})
        assert ok.status_code == 303 and ok.headers["location"] == "/"  # no open redirect
        cookie = next(c for c in ok.headers.get_list("set-cookie") if "undistort_token" in c)
        lowered = cookie.lower()
        assert "httponly" in lowered and "samesite=strict" in lowered and "path=/" in lowered
        assert "secure" not in lowered  # plain http on loopback; https gets Secure
        # the cookie authenticates the pages and reads
        assert http.get("/").status_code == 200
        assert http.get("/cameras").status_code == 200
        # a change with the cookie alone is refused without the CSRF header ...
        r = http.post("/cameras", json={"id": "cookie-cam"})
        assert r.status_code == 403 and "X-CSRF-Token" in r.json()["detail"]
        # ... and accepted with it (the pages' script reads the second cookie)
        csrf = http.cookies["undistort_csrf"]
        r = http.post("/cameras", json={"id": "cookie-cam"}, headers={"X-CSRF-Token": csrf})
        assert r.status_code == 201, r.text
        # the write token's role: no DELETE
        r = http.delete("/cameras/cookie-cam", headers={"X-CSRF-Token": csrf})
        assert r.status_code == 403
        out = http.post("/logout")
        assert out.status_code == 303
        http.cookies.clear()
        assert http.get("/cameras").status_code == 401


# -- HEAD, 405, redirects -------------------------------------------------------------------


def test_head_on_every_get_route_and_405_allow(roles: Server) -> None:
    with roles.client(headers=bearer(READ), follow_redirects=False) as http:
        for path in ("/healthz", "/readyz", "/metrics", "/cameras", f"/cameras/{CAM}/profile"):
            get, head = http.get(path), http.head(path)
            assert head.status_code == get.status_code == 200, path
            assert (
                head.content == b"" and head.headers["content-type"] == get.headers["content-type"]
            )
        r = http.put("/cameras")
        assert r.status_code == 405 and r.json()["error"] == "method_not_allowed"
        assert r.headers["allow"] == "GET, HEAD, POST"
        r = http.post(f"/cameras/{CAM}")
        assert r.status_code == 405 and r.headers["allow"] == "DELETE, GET, HEAD"


def test_trailing_slash_redirect_does_not_reflect_the_host(roles: Server) -> None:
    with roles.client(headers=bearer(READ), follow_redirects=False) as http:
        r = http.get("/cameras/?x=1", headers={"Host": "evil.example"})
        assert r.status_code == 307 and r.headers["location"] == "/cameras?x=1"
    status, data, _ = raw(roles, request_head("GET", "//evil.example/", bearer(READ)))
    assert status == 404 and b'"not_found"' in data and b"location" not in data.lower()


def test_errors_are_json_on_unknown_routes(roles: Server) -> None:
    with httpx.Client(base_url=roles.url, headers=bearer(READ)) as http:
        r = http.get("/no/such/route")
        assert r.status_code == 404 and r.json()["error"] == "not_found"


# -- slow clients ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A server with short head deadlines and small connection bounds."""
    env = {
        "UNDISTORT_HEADER_TIMEOUT_SECONDS": "2",
        "UNDISTORT_MAX_CONNECTIONS_PER_CLIENT": "40",
        "UNDISTORT_MAX_CONNECTIONS": "100",
        "UNDISTORT_MAX_HEADER_BYTES": "8192",
    }
    server = start_server(tmp_path_factory.mktemp("guarded"), env)
    yield server
    server.stop()


def _half_open(server: Server, source: str, n: int) -> list[socket.socket]:
    """``n`` connections from ``source`` that send half a request head and stop."""
    parts = urlsplit(server.url)
    out = []
    for _ in range(n):
        sock = socket.create_connection(
            (parts.hostname, parts.port), timeout=10, source_address=(source, 0)
        )
        sock.sendall(b"GET /cameras HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
        out.append(sock)
    return out


def test_half_sent_head_is_answered_408_and_closed(guarded: Server) -> None:
    start = time.monotonic()
    (sock,) = _half_open(guarded, "127.0.0.1", 1)
    with sock:
        data = _answer_of(sock)
    took = time.monotonic() - start
    assert data.startswith(b"HTTP/1.1 408 ") and b'"timeout"' in data, data
    assert 1.5 < took < 8, took
    # a kept-alive connection gets the same deadline for its next request's head
    parts = urlsplit(guarded.url)
    with socket.create_connection((parts.hostname, parts.port), timeout=10) as sock:
        sock.sendall(request_head("GET", "/healthz", {}))
        first = sock.recv(4096)
        assert first.startswith(b"HTTP/1.1 200 "), first
        sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")  # and never the blank line
        rest = _answer_of(sock)  # the first answer's body may come in this read too
        assert rest.split(b"HTTP/1.1 ", 1)[-1].startswith(b"408 "), rest


def test_oversized_head_is_431(guarded: Server) -> None:
    head = request_head("GET", "/healthz", {"X-Big": "a" * 20_000})
    status, data, _ = raw(guarded, head)
    assert status == 431 and b'"too_large"' in data, data[:200]


def test_connection_bounds_keep_normal_clients_served(guarded: Server) -> None:
    """40 half-open connections fill one client's share: that client's next connection is
    503 at once, while another client (another loopback address) is served normally."""
    socks = _half_open(guarded, "127.0.0.2", 40)
    try:
        parts = urlsplit(guarded.url)
        with socket.create_connection(
            (parts.hostname, parts.port), timeout=10, source_address=("127.0.0.2", 0)
        ) as extra:
            extra.sendall(request_head("GET", "/healthz", {}))
            data = _answer_of(extra)
        assert data.startswith(b"HTTP/1.1 503 ") and b"retry-after: 1" in data.lower(), data
        start = time.monotonic()
        r = httpx.get(f"{guarded.url}/healthz", timeout=5)
        assert r.status_code == 200 and time.monotonic() - start < 2
    finally:
        for s in socks:
            s.close()

    # the half-open ones are gone; the client may connect again
    def served() -> bool:
        with socket.create_connection(
            (parts.hostname, parts.port), timeout=10, source_address=("127.0.0.2", 0)
        ) as again:
            again.sendall(request_head("GET", "/healthz", {}))
            return again.recv(4096).startswith(b"HTTP/1.1 200 ")

    wait_for(served, 10, "the client's connections to be released")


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


def _json_error(r: httpx.Response, status: int, code: str) -> str:
    assert r.status_code == status, (r.status_code, r.text[:300])
    assert r.headers["content-type"] == "application/json", r.headers
    body = r.json()
    assert set(body) == {"error", "detail"} and body["error"] == code, body
    assert "OpenCV(" not in body["detail"] and ".cpp" not in body["detail"], body
    return str(body["detail"])


def test_unbounded_versions_are_422(roles: Server) -> None:
    with roles.client(headers=bearer(ADMIN)) as http:
        for path in ("report", "maps", "profile"):
            for version in (str(10**20), str(2**31), "10^20", "-1"):
                r = http.get(f"/cameras/{CAM}/{path}", params={"version": version})
                _json_error(r, 422, "invalid_input")
        r = http.post(f"/cameras/{CAM}/profile/activate", json={"version": 2**31})
        _json_error(r, 422, "invalid_input")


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
        detail = _json_error(r, status, "too_large" if status == 413 else "invalid_input")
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
            _json_error(r, 422, "invalid_input")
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
        _json_error(r, 422, "invalid_input")


def test_strict_types(roles: Server) -> None:
    with roles.client(headers=bearer(WRITE)) as http:
        for version in (True, "1", 1.0):
            r = http.post(f"/cameras/{CAM}/profile/activate", json={"version": version})
            _json_error(r, 422, "invalid_input")
        for pts in ([["1e2", "2"]], [[True, 2.0]], [[1.0, None]]):
            r = http.post(f"/cameras/{CAM}/undistort-points", json={"points": pts})
            _json_error(r, 422, "invalid_input")
        r = http.post("/cameras", json={"id": 123})
        _json_error(r, 422, "invalid_input")
        ok = http.post(f"/cameras/{CAM}/undistort-points", json={"points": [[100, 200]]})
        assert ok.status_code == 200  # an integer is a number


def test_control_characters_are_refused_at_the_door(roles: Server) -> None:
    with roles.client(headers=bearer(WRITE)) as http:
        r = http.post("/cameras", json={"id": "nul-cam", "description": "a\x00b"})
        _json_error(r, 422, "invalid_input")
        r = http.post("/cameras", json={"id": "nul-cam", "description": "line 1\nline 2\tok"})
        assert r.status_code == 201
        r = http.post(
            "/cameras/nul-cam/calibrations",
            files={"points": ("a\x00b.json", b"{}", "application/json")},
        )
        _json_error(r, 422, "invalid_input")


@pytest.mark.postgres
def test_postgres_nul_and_big_versions_are_4xx(tmp_path: Path, pg_url: str) -> None:
    server = start_server(tmp_path, {"UNDISTORT_DATABASE_URL": pg_url})
    try:
        with server.client() as http:
            assert http.post("/cameras", json={"id": "pg-cam"}).status_code == 201
            _json_error(
                http.post("/cameras", json={"id": "x", "description": "\x00"}), 422, "invalid_input"
            )
            for version in (str(2**31), str(10**20)):
                r = http.get("/cameras/pg-cam/report", params={"version": version})
                _json_error(r, 422, "invalid_input")
            r = http.post(
                "/cameras/pg-cam/calibrations",
                files={"points": ("\x00.json", b"{}", "application/json")},
            )
            _json_error(r, 422, "invalid_input")
    finally:
        server.stop()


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
        _json_error(r, 422, "invalid_input")
        assert http.get(f"/cameras/{CAM}/profile/versions").json() == before


def test_unknown_piecewise_sizes_are_refused_before_a_job(roles: Server) -> None:
    with roles.client(headers=bearer(WRITE)) as http:
        r = http.post(
            f"/cameras/{CAM}/calibrations",
            files={"points": ("p.json", b"{}", "application/json")},
            data={"model": "piecewise-99999"},
        )
        _json_error(r, 422, "invalid_input")
        assert http.get(f"/cameras/{CAM}/calibrations").json() == []


def test_lists_are_paginated_without_heavy_arrays(tmp_path: Path) -> None:
    server = start_server(tmp_path, {})
    try:
        with server.client() as http:
            for i in range(5):
                assert http.post("/cameras", json={"id": f"cam-{i}"}).status_code == 201
            first = http.get("/cameras", params={"limit": 2})
            assert [c["id"] for c in first.json()] == ["cam-0", "cam-1"]
            assert first.headers["link"] == '</cameras?limit=2&offset=2>; rel="next"'
            rest = http.get("/cameras", params={"limit": 10, "offset": 4})
            assert [c["id"] for c in rest.json()] == ["cam-4"] and "link" not in rest.headers
            _json_error(http.get("/cameras", params={"limit": 10**6}), 422, "invalid_input")
            doc = boards.true_profile().to_json()
            for _ in range(3):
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
    finally:
        server.stop()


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
        _json_error(r, 422, "invalid_input")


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
    server = start_server(tmp_path, env)
    try:
        with server.client() as http:
            assert http.post("/cameras", json={"id": CAM}).status_code == 201
            doc = boards.true_profile().to_json()
            assert http.put(f"/cameras/{CAM}/profile", content=doc).status_code == 201
            r = http.get(f"/cameras/{CAM}/maps", params={"width": 8192, "height": 8192})
            assert "over the limit" in _json_error(r, 422, "invalid_input")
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
    finally:
        server.stop()


def test_docs_follow_reads_unless_configured_open(tmp_path: Path) -> None:
    env = {
        "UNDISTORT_READ_TOKENS": "r",
        "UNDISTORT_WRITE_TOKENS": "w",
        "UNDISTORT_GUARD_DOCS": "false",
    }
    server = start_server(tmp_path, env)
    try:
        with server.client() as http:
            for path in ("/docs", "/redoc", "/openapi.json"):
                assert http.get(path).status_code == 200, path
            assert http.get("/cameras").status_code == 401
            assert (
                http.get("/openapi.json").json()["paths"]["/cameras"]["get"]["x-required-role"]
                == "read"
            )
    finally:
        server.stop()


def test_unparseable_request_is_the_json_error_body(guarded: Server) -> None:
    status, data, _ = raw(guarded, b"GET / HTTP/1.1\r\nHost: x\r\nBad Header Line\r\n\r\n")
    assert status == 400 and b"application/json" in data and b'"bad_request"' in data, data


def test_opencv_messages_are_put_in_words() -> None:
    """A real cv2.error text (OpenCV's own, from a failing call here) loses its source
    path and assertion in every detail the service sends."""
    from service.handlers import public_detail

    with pytest.raises(cv2.error) as caught:
        cv2.remap(np.zeros((0, 0), np.uint8), np.zeros((2, 2), np.float32), None, cv2.INTER_LINEAR)
    text = f"the image cannot be corrected: {caught.value}"
    assert ".cpp" in text and "OpenCV(" in text  # what OpenCV says
    said = public_detail(text)
    assert ".cpp" not in said and "OpenCV(" not in said and "remap" in said, said
    assert said.startswith("the image cannot be corrected: OpenCV's ")
