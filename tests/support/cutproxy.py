"""A loopback TCP proxy in front of a real server that can fail the way networks do.

Modes: ``pass`` (forward), ``cut`` (close the connection after ``cut_after`` bytes of the
answer: a server killed mid-download), ``refuse`` (the port closed: connection refused)
and ``error`` (answer 503 with the service's JSON error body). The URL stays the same,
so a client's cache (keyed by URL) sees one service going down and coming back.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager, suppress

from tests.support.server import free_port

ERROR_503 = (
    b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n"
    b"Content-Length: 61\r\nConnection: close\r\n\r\n"
    b'{"error": "unavailable", "detail": "the database is down 42"}'
)


class CutProxy:
    def __init__(self, upstream_port: int) -> None:
        self.upstream = upstream_port
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.mode = "pass"
        self.cut_after = 0
        self._listener: socket.socket | None = None
        self._threads: list[threading.Thread] = []
        self.set_mode("pass")

    def set_mode(self, mode: str, cut_after: int = 0) -> None:
        self.mode, self.cut_after = mode, cut_after
        if mode == "refuse":
            self._close_listener()
        elif self._listener is None:
            s = socket.socket()
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", self.port))
            s.listen(16)
            self._listener = s
            t = threading.Thread(target=self._accept, args=(s,), daemon=True)
            t.start()
            self._threads.append(t)

    def _close_listener(self) -> None:
        if self._listener is not None:
            with suppress(OSError):
                self._listener.shutdown(socket.SHUT_RDWR)
            self._listener.close()
            self._listener = None

    def _accept(self, listener: socket.socket) -> None:
        while True:
            try:
                conn, _ = listener.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        with conn:
            if self.mode == "error":
                with suppress(OSError):
                    conn.recv(65536)
                    conn.sendall(ERROR_503)
                return
            try:
                up = socket.create_connection(("127.0.0.1", self.upstream))
            except OSError:
                return
            with up:
                threading.Thread(target=self._pipe, args=(conn, up), daemon=True).start()
                sent = 0
                while True:
                    try:
                        data = up.recv(65536)
                    except OSError:
                        return
                    if not data:
                        return
                    if self.mode == "cut" and sent + len(data) >= self.cut_after:
                        with suppress(OSError):
                            conn.sendall(data[: max(self.cut_after - sent, 0)])
                        for s in (conn, up):  # FIN now, also to the thread reading conn
                            with suppress(OSError):
                                s.shutdown(socket.SHUT_RDWR)
                        return  # the answer stops mid-body
                    try:
                        conn.sendall(data)
                    except OSError:
                        return
                    sent += len(data)

    @staticmethod
    def _pipe(src: socket.socket, dst: socket.socket) -> None:
        while True:
            try:
                data = src.recv(65536)
                if not data:
                    return
                dst.sendall(data)
            except OSError:
                return

    def close(self) -> None:
        self._close_listener()


@contextmanager
def cut_proxy(upstream_url: str) -> Iterator[CutProxy]:
    proxy = CutProxy(int(upstream_url.rsplit(":", 1)[1]))
    try:
        yield proxy
    finally:
        proxy.close()
