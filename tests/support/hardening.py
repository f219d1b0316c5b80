"""Helpers of the hardening tests (tests/service/test_hardening_*.py): real servers, raw sockets.

The ``roles`` server has a token list per role and a camera with a profile; the
``guarded`` server has short head deadlines and small connection bounds (their
fixtures are in tests/service/conftest.py). Requests that no HTTP client would
send (half a head, a body that never comes) go out on plain sockets.
"""

from __future__ import annotations

import socket
import time
from typing import Any
from urllib.parse import urlsplit

import httpx

from tests.support.server import Server
from tests.support.service import assert_error

READ, WRITE, ADMIN = "read-tok-1", "write-tok-2", "admin-tok-3"
#: The camera of the ``roles`` server (it holds the true profile of tests.support.boards).
CAM = "hard-cam"
ROLES_ENV = {
    "UNDISTORT_READ_TOKENS": READ,
    "UNDISTORT_WRITE_TOKENS": WRITE,
    "UNDISTORT_ADMIN_TOKENS": ADMIN,
    "UNDISTORT_JOB_WORKERS": "1",
    "UNDISTORT_BODY_IDLE_SECONDS": "2",
}
#: Connection bounds of the ``guarded`` server; its head deadline is ``HEADER_TIMEOUT`` s.
BOUNDS_ENV = {
    "UNDISTORT_MAX_CONNECTIONS_PER_CLIENT": "40",
    "UNDISTORT_MAX_CONNECTIONS": "100",
    "UNDISTORT_MAX_HEADER_BYTES": "8192",
}
HEADER_TIMEOUT = 2.0


def bearer(token: str | None) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"} if token else {}


def raw(server: Server, head: bytes, wait: float = 10.0) -> tuple[int, bytes, float]:
    """Send ``head`` (request line and headers, maybe a body start) on a fresh socket;
    the status, the bytes answered and the seconds it took."""
    parts = urlsplit(server.url)
    start = time.monotonic()
    with socket.create_connection((parts.hostname, parts.port), timeout=wait) as sock:
        sock.sendall(head)
        data = answer_of(sock, whole=lambda d: len(d.partition(b"\r\n\r\n")[2]) >= 10)
    return status_of(data), data, time.monotonic() - start


def status_of(data: bytes) -> int:
    """The status code of an HTTP/1.1 answer's bytes; 0 when nothing like one arrived."""
    return int(data.split(b" ", 2)[1]) if data.startswith(b"HTTP/1.1 ") else 0


def answer_of(sock: socket.socket, whole: Any = lambda data: False) -> bytes:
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


def half_open(server: Server, source: str, n: int) -> list[socket.socket]:
    """``n`` connections from ``source`` that send half a request head and stop."""
    parts = urlsplit(server.url)
    out = []
    for _ in range(n):
        sock = socket.create_connection(
            (parts.hostname, parts.port), timeout=30, source_address=(source, 0)
        )
        sock.sendall(b"GET /cameras HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
        out.append(sock)
    return out


def json_error(r: httpx.Response, status: int, code: str) -> str:
    """The project's JSON error (tests.support.service.assert_error), sent as JSON and
    without OpenCV's source paths; its detail."""
    body = assert_error(r, status, code)
    assert r.headers["content-type"] == "application/json", r.headers
    assert "OpenCV(" not in body["detail"] and ".cpp" not in body["detail"], body
    return str(body["detail"])
