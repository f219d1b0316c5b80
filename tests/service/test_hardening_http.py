"""The service protects itself (issue 12), checked on real ``undistort serve`` processes:
HEAD / 405 / redirects, slow clients and connection bounds, unparseable requests.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path
from urllib.parse import urlsplit

import cv2
import httpx
import numpy as np
import pytest

from tests.support.hardening import (
    BOUNDS_ENV,
    CAM,
    HEADER_TIMEOUT,
    READ,
    answer_of,
    bearer,
    half_open,
    raw,
    request_head,
)
from tests.support.server import Server, start_server, wait_for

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


def test_half_sent_head_is_answered_408_and_closed(guarded: Server) -> None:
    start = time.monotonic()
    (sock,) = half_open(guarded, "127.0.0.1", 1)
    with sock:
        data = answer_of(sock)
    took = time.monotonic() - start
    # answered and closed (within the socket's 30 s), and not before the deadline
    assert data.startswith(b"HTTP/1.1 408 ") and b'"timeout"' in data, data
    assert took >= HEADER_TIMEOUT - 0.5, took
    # a kept-alive connection gets the same deadline for its next request's head
    parts = urlsplit(guarded.url)
    with socket.create_connection((parts.hostname, parts.port), timeout=10) as sock:
        sock.sendall(request_head("GET", "/healthz", {}))
        first = sock.recv(4096)
        assert first.startswith(b"HTTP/1.1 200 "), first
        sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")  # and never the blank line
        rest = answer_of(sock)  # the first answer's body may come in this read too
        assert rest.split(b"HTTP/1.1 ", 1)[-1].startswith(b"408 "), rest


def test_oversized_head_is_431(guarded: Server) -> None:
    head = request_head("GET", "/healthz", {"X-Big": "a" * 20_000})
    status, data, _ = raw(guarded, head)
    assert status == 431 and b'"too_large"' in data, data[:200]


def test_connection_bounds_keep_normal_clients_served(tmp_path: Path) -> None:
    """40 half-open connections fill one client's share: that client's next connection is
    503 at once, while another client (another loopback address) is served normally, and
    the first client's share is still full after that (so the other was served beside
    the half-open ones, not after them). A head deadline of 300 s keeps them open for the
    whole test however slow the machine, instead of a bound on the seconds it took."""
    env = {**BOUNDS_ENV, "UNDISTORT_HEADER_TIMEOUT_SECONDS": "300"}
    server = start_server(tmp_path, env)
    parts = urlsplit(server.url)

    def answer_to(source: str) -> bytes:
        with socket.create_connection(
            (parts.hostname, parts.port), timeout=30, source_address=(source, 0)
        ) as sock:
            sock.sendall(request_head("GET", "/healthz", {}))
            return answer_of(sock, whole=lambda d: b"\r\n\r\n" in d)

    try:
        socks = half_open(server, "127.0.0.2", 40)
        try:
            data = answer_to("127.0.0.2")
            assert data.startswith(b"HTTP/1.1 503 ") and b"retry-after: 1" in data.lower(), data
            data = answer_to("127.0.0.1")
            assert data.startswith(b"HTTP/1.1 200 "), data
            assert answer_to("127.0.0.2").startswith(b"HTTP/1.1 503 ")  # still full
        finally:
            for s in socks:
                s.close()
        # the half-open ones are gone; the client may connect again
        wait_for(
            lambda: answer_to("127.0.0.2").startswith(b"HTTP/1.1 200 "),
            30,
            "the client's connections to be released",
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
