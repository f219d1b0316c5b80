"""The service protects itself (issue 12), checked on real ``undistort serve`` processes:
roles and tokens, authentication before the body, body limits and timeouts, the web login.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from tests.support.hardening import (
    ADMIN,
    CAM,
    READ,
    WRITE,
    bearer,
    raw,
    request_head,
)
from tests.support.server import Server, serving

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
            elif token is None and (path.startswith("/ui/") or path == "/docs"):  # HTML pages
                assert r.status_code == 303 and r.headers["location"].startswith("/login?"), where
            else:
                assert r.status_code == (401 if token is None else 403), where
                assert r.json()["error"] in ("unauthorized", "forbidden"), where
                if token is None:
                    assert r.headers["www-authenticate"] == "Bearer"


def test_api_tokens_are_write_tokens_and_admins_without_admin_tokens(tmp_path: Path) -> None:
    """UNDISTORT_API_TOKENS (the former name) still guards every change, DELETE included,
    and reads stay open while no read tokens are set."""
    with serving(tmp_path, {"UNDISTORT_API_TOKENS": "legacy"}) as server, server.client() as http:
        assert http.post("/cameras", json={"id": "c1"}).status_code == 401
        assert http.post("/cameras", json={"id": "c1"}, headers=bearer("legacy")).status_code == 201
        assert http.get("/cameras").status_code == 200
        assert http.delete("/cameras/c1").status_code == 401
        assert http.delete("/cameras/c1", headers=bearer("legacy")).status_code == 204
        assert http.get("/readyz").json()["warnings"] == []


def test_only_read_tokens_warns_at_start_and_in_readyz(tmp_path: Path) -> None:
    with serving(tmp_path, {"UNDISTORT_READ_TOKENS": "reader"}) as server:
        with server.client() as http:
            warnings = http.get("/readyz").json()["warnings"]
        assert warnings and "anyone may create" in warnings[0]
        assert "INSECURE CONFIGURATION" in server.log.read_text()


# -- authentication before the body -----------------------------------------------------------


@pytest.mark.parametrize(
    "path", [f"/cameras/{CAM}/undistort-points", f"/cameras/{CAM}/calibrations", "/cameras"]
)
def test_unauthenticated_big_body_is_refused_before_it_is_sent(roles: Server, path: str) -> None:
    """A 40 MB body announced without a token: 401 at once, not one body byte read."""
    head = request_head(
        "POST", path, {"Content-Type": "application/json", "Content-Length": str(40 * 2**20)}
    )
    status, data, _ = raw(roles, head)
    # Answered without waiting for the body (it never comes): a server that read it
    # first would answer 408 once the 2 s body idle limit passed, never 401.
    assert status == 401, data[:300]
    assert b'"unauthorized"' in data and b"connection: close" in data.lower()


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
    status, data, seconds = raw(roles, head + b'{"version"', wait=60)
    # answered at all (within the 60 s the socket waits): not kept open; and not before
    # the idle limit (a lower bound holds on a busy machine, an upper one does not)
    assert status == 408, data[:300]
    assert b'"timeout"' in data
    assert seconds >= 1.5, seconds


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


def test_docs_follow_reads_unless_configured_open(tmp_path: Path) -> None:
    env = {
        "UNDISTORT_READ_TOKENS": "r",
        "UNDISTORT_WRITE_TOKENS": "w",
        "UNDISTORT_GUARD_DOCS": "false",
    }
    with serving(tmp_path, env) as server, server.client() as http:
        for path in ("/docs", "/redoc", "/openapi.json"):
            assert http.get(path).status_code == 200, path
        assert http.get("/cameras").status_code == 401
        assert (
            http.get("/openapi.json").json()["paths"]["/cameras"]["get"]["x-required-role"]
            == "read"
        )
