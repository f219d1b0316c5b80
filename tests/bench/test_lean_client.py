"""bench.bench_service's raw-socket client: what it sends and reads is the whole message.

Its figures are the service rows of docs/benchmarks.md, so a client that dropped or
reordered bytes would make them meaningless; these check it against a socket pair
and against Python's own HTTP server (an independent HTTP/1.1 implementation).
"""

from __future__ import annotations

import os
import socket
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from bench.bench_service import LeanClient, send_parts


def test_send_parts_delivers_every_byte_in_order_across_partial_sends() -> None:
    parts = (b"head\r\n\r\n", os.urandom(3 << 20), b"", os.urandom(12345))
    a, b = socket.socketpair()
    a.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
    a.settimeout(30)  # a socket with a timeout sends what fits: many partial sends
    received = bytearray()

    def read() -> None:
        while len(received) < sum(map(len, parts)):
            received.extend(b.recv(1 << 16))

    reader = threading.Thread(target=read)
    reader.start()
    try:
        send_parts(a, parts)
        reader.join(timeout=30)
    finally:
        a.close()
        b.close()
    assert bytes(received) == b"".join(parts)


class _Echo(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"  # keep-alive, as the service

    def do_POST(self) -> None:
        body = self.rfile.read(int(self.headers["Content-Length"]))
        answer = self.headers["Content-Type"].encode() + b"\n" + body[::-1]
        self.send_response(200)
        self.send_header("Content-Length", str(len(answer)))
        self.end_headers()
        self.wfile.write(answer)

    def log_message(self, *args: object) -> None:
        pass


@pytest.fixture
def echo_url() -> Iterator[str]:
    server = ThreadingHTTPServer(("127.0.0.1", 0), _Echo)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def test_posts_the_body_and_reads_the_answer_on_one_connection(echo_url: str) -> None:
    client = LeanClient(echo_url)
    try:
        for size in (1, 70_000, 2 << 20):  # below, near and far over one recv's 64 KiB
            body = os.urandom(size)
            status, answer = client.request("POST", "/x", body, "image/jpeg")
            assert status == 200 and bytes(answer) == b"image/jpeg\n" + body[::-1]
    finally:
        client.close()
