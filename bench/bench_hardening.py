"""``python -m bench hardening``: the service under hostile clients (issue 12), on loopback.

Three bounded measurements against real ``undistort serve`` processes
(127.0.0.1 only; every loop has a deadline):

1. An unauthenticated 40 MB body to ``/undistort-points``: how long until the
   401 arrives while the client keeps sending, and ``/healthz`` latency from
   another connection meanwhile.
2. 300 half-open connections (half a request head each, from 127.0.0.2) and a
   normal client (127.0.0.1): its ``/healthz`` latency, how many of the 300 the
   server kept, and how long until the head deadline closed them.
3. Four concurrent map requests at the default maximum size (8192x4096 =
   ``max_map_pixels``) and what 8192x8192 gets now; the server's peak memory
   (VmHWM) against its memory before, and the time the four took.

Written to docs/benchmarks.md, section ``hardening``.
"""

from __future__ import annotations

import contextlib
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path
from urllib.parse import urlsplit

import httpx

from tests.support import boards
from tests.support.procs import memory_bytes
from tests.support.server import Server, start_server

TOKEN = "bench-write-token"
BODY_BYTES = 40 * 2**20
HALF_OPEN = 300
#: The largest map the default settings allow, and the 8192x8192 of the issue.
MAP_SIZE, OLD_SIZE = (8192, 4096), (8192, 8192)


def _ms(seconds: float) -> str:
    return f"{seconds * 1000:.1f} ms"


def _healthz_probe(url: str, stop: threading.Event, out: list[float]) -> None:
    with httpx.Client(timeout=30) as http:
        while not stop.is_set():
            t0 = time.perf_counter()
            http.get(f"{url}/healthz")
            out.append(time.perf_counter() - t0)
            stop.wait(0.02)


def big_unauthenticated_body(server: Server) -> str:
    parts = urlsplit(server.url)
    latencies: list[float] = []
    stop = threading.Event()
    probe = threading.Thread(target=_healthz_probe, args=(server.url, stop, latencies))
    probe.start()
    time.sleep(0.3)  # a baseline of probes before the body starts (pacing, not sync)
    before = len(latencies)
    head = (
        "POST /cameras/cam/undistort-points HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        f"Content-Type: application/json\r\nContent-Length: {BODY_BYTES}\r\n\r\n"
    ).encode()
    chunk = b"[[1.5,2.5]," * 6000
    sent, status = 0, b""
    t0 = time.perf_counter()
    with socket.create_connection((parts.hostname, parts.port), timeout=30) as sock:
        sock.sendall(head)
        sock.setblocking(False)
        deadline = t0 + 60
        while time.perf_counter() < deadline and not status:
            with contextlib.suppress(BlockingIOError):
                status = sock.recv(64)
            if status:
                break
            if sent < BODY_BYTES:
                try:
                    sent += sock.send(chunk[: BODY_BYTES - sent])
                except (BlockingIOError, BrokenPipeError, ConnectionResetError):
                    time.sleep(0.001)
    refused = time.perf_counter() - t0
    time.sleep(0.3)
    stop.set()
    probe.join(10)
    during = latencies[before:] or latencies
    return (
        f"| unauthenticated 40 MB body to /undistort-points | {status.split(b' ')[1].decode()} "
        f"after {_ms(refused)} ({sent / 2**20:.1f} MiB sent by then) | /healthz meanwhile: "
        f"median {_ms(statistics.median(during))}, max {_ms(max(during))} "
        f"({len(during)} probes) |"
    )


def half_open_connections(server: Server) -> str:
    parts = urlsplit(server.url)
    socks: list[socket.socket] = []
    refused = 0
    for _ in range(HALF_OPEN):
        s = socket.create_connection(
            (parts.hostname, parts.port), timeout=10, source_address=("127.0.0.2", 0)
        )
        s.sendall(b"GET /cameras HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
        socks.append(s)
    t_open = time.perf_counter()
    latencies = []
    with httpx.Client(base_url=server.url, timeout=30) as http:
        for _ in range(50):
            t0 = time.perf_counter()
            assert http.get("/healthz").status_code == 200
            latencies.append(time.perf_counter() - t0)
    closed_at: list[float] = []
    for s in socks:
        s.settimeout(max(0.1, t_open + 30 - time.perf_counter()))
        try:
            data = s.recv(4096)
        except (TimeoutError, ConnectionResetError):
            data = b""
        if data.startswith(b"HTTP/1.1 503"):
            refused += 1
        elif data.startswith(b"HTTP/1.1 408"):
            closed_at.append(time.perf_counter() - t_open)
        s.close()
    latencies.sort()
    kept = HALF_OPEN - refused
    last = f"{max(closed_at):.1f} s" if closed_at else "never"
    return (
        f"| {HALF_OPEN} half-open connections (one client address) | {kept} kept, "
        f"{refused} refused at once (503, per-client bound), the kept ones 408 and closed "
        f"within {last} | normal client /healthz: median {_ms(statistics.median(latencies))}, "
        f"p99 {_ms(latencies[int(0.99 * len(latencies)) - 1])} (50 requests) |"
    )


def concurrent_maps(server: Server) -> str:
    pid = server.proc.pid
    with server.client() as http:
        # warm: the numerical code loaded and compiled, one small map built
        http.get("/cameras/cam/maps", params={"width": 640, "height": 480, "alpha": 0.5})
        old = http.get("/cameras/cam/maps", params={"width": OLD_SIZE[0], "height": OLD_SIZE[1]})
    base = memory_bytes(pid, "VmRSS")
    answers: list[int] = []

    def fetch(alpha: float) -> None:
        with server.client() as http:
            r = http.get(
                "/cameras/cam/maps",
                params={"width": MAP_SIZE[0], "height": MAP_SIZE[1], "alpha": alpha},
                timeout=300,
            )
            answers.append(r.status_code)

    t0 = time.perf_counter()
    threads = [threading.Thread(target=fetch, args=(a,)) for a in (0.0, 0.25, 0.75, 1.0)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(300)
    took = time.perf_counter() - t0
    peak = memory_bytes(pid, "VmHWM")
    w, h = MAP_SIZE
    return (
        f"| 4 concurrent {w}x{h} float32 maps (the default max_map_pixels) | statuses "
        f"{sorted(answers)} in {took:.1f} s; peak RSS {peak / 2**20:.0f} MiB, "
        f"{(peak - base) / 2**20:.0f} MiB over the warm server "
        f"(budget 1024 MiB of builds + 512 MiB maps cache) | {OLD_SIZE[0]}x{OLD_SIZE[1]}: "
        f"{old.status_code} {old.json()['error']} at once |"
    )


def idle_healthz(server: Server) -> str:
    """The baseline of the same run: /healthz with nothing else going on."""
    latencies = []
    with httpx.Client(base_url=server.url, timeout=30) as http:
        for _ in range(50):
            t0 = time.perf_counter()
            http.get("/healthz")
            latencies.append(time.perf_counter() - t0)
    return (
        f"| baseline: /healthz of the idle server | 200 | median "
        f"{_ms(statistics.median(latencies))}, max {_ms(max(latencies))} (50 requests) |"
    )


def run() -> str:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        env = {"UNDISTORT_API_TOKENS": TOKEN, "UNDISTORT_READ_TOKENS": "bench-read-token"}
        server = start_server(Path(tmp) / "auth", env)
        try:
            rows.append(idle_healthz(server))
            rows.append(big_unauthenticated_body(server))
            rows.append(half_open_connections(server))
        finally:
            server.stop()
        server = start_server(Path(tmp) / "maps", {})
        try:
            with server.client() as http:
                http.post("/cameras", json={"id": "cam"})
                http.put("/cameras/cam/profile", content=boards.true_profile().to_json())
            rows.append(concurrent_maps(server))
        finally:
            server.stop()
    return "\n".join(
        [
            "## Hardening (issue 12)",
            "",
            "Real `undistort serve` processes on loopback with the default settings "
            "(tokens set for the first three rows). `python -m bench hardening`. Measured on "
            "a shared 2-core machine (load average about 12 from other work): compare the "
            "rows with the idle baseline of the same run, not with a quiet machine.",
            "",
            "| case | what the server did | meanwhile |",
            "|---|---|---|",
            *rows,
            "",
            "Before these bounds (the issue's measurements): the 40 MB body was answered 401 "
            "after 5-34 s with /healthz waiting up to 32 s; ~20 000 half-open connections used "
            "every file descriptor; four 8192x8192 maps took 4.7 GB. Now the token is checked "
            "before the body is read, a client address keeps at most 200 connections and every "
            "unfinished request head is closed after 10 s, and map builds reserve about 24 "
            "bytes a pixel of a 1 GiB budget: four maximum-size (8192x4096) builds of about "
            "800 MB each run one after the other instead of 3.2 GB at once, and 8192x8192 is "
            "over the default size limit.",
        ]
    )


if __name__ == "__main__":
    print(run())
