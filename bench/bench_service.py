"""The REST service (issue 5) on loopback against the same work done in-process.

A real ``undistort serve`` (tests.support.server, SQLite in a temporary directory) with one
1920x1080 piecewise profile, one httpx client with keep-alive:

* ``GET maps`` on a cache hit (float32 and fixed16) against serialising the
  same arrays in-process (``np.savez`` to memory, the body the service sends);
* ``POST undistort`` of a JPEG against in-process decode + ``calib.maps.remap_image``
  (the route's call, the same float32 tables) + JPEG encode.

Targets (issue 16): maps <= 1.5x, images <= 1.2x the in-process baseline
(median). The methods take turns (bench.timing), so load on the shared machine
hits both; the comparison runs alone and beside a CPU-bound process.
Then a mixed load against 2 HTTP workers: requests/s, p50/p99 latency, errors.
"""

from __future__ import annotations

import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path
from urllib.parse import urlsplit

import cv2
import httpx
import numpy as np

from bench.timing import MODES, Timing, contention, interleaved, load_average, ms
from calib.camera import Intrinsics
from calib.maps import RemapTables, build_maps, remap_image
from calib.models import make_model
from calib.profiles import Profile
from service.maps_service import npz_bytes
from tests.support.server import start_server

SIZE = (1920, 1080)
MAPS_TARGET = 1.5
IMAGE_TARGET = 1.2
ROUNDS = 15
#: The images' rounds: their ratio's margin is a few per cent, and over 15 rounds the
#: median moved by about as much from run to run (docs/benchmarks.md, "Figures behind
#: the code").
IMAGE_ROUNDS = 31
LOAD_SECONDS = 15.0
LOAD_CLIENTS = 4
CAMERA = "bench-cam"
JOB_ENV = {"UNDISTORT_JOB_WORKERS": "1"}


def profile() -> Profile:
    K = Intrinsics(1100.0, 0.0, 1100.0, 959.5, 539.5)
    lens = make_model("piecewise", {"f1": 0.96, "d1": -0.09, "f2": 0.88}, r2=1.0)
    return Profile(K, lens, SIZE)


def test_image() -> np.ndarray:
    """A 1920x1080 colour image with edges and texture (JPEG-encodes like a photograph)."""
    rng = np.random.default_rng(5)
    y, x = np.mgrid[0 : SIZE[1], 0 : SIZE[0]]
    board = (((x // 60) + (y // 60)) % 2 * 160 + 40).astype(np.float32)
    noise = rng.normal(0, 12, (SIZE[1], SIZE[0], 3)).astype(np.float32)
    image = board[..., None] + noise + np.stack([x / 20, y / 12, (x + y) / 30], axis=-1)
    return np.clip(image, 0, 255).astype(np.uint8)


def _setup(http: httpx.Client) -> None:
    http.post("/cameras", json={"id": CAMERA})
    r = http.put(f"/cameras/{CAMERA}/profile", content=profile().to_json())
    r.raise_for_status()


class LeanClient:
    """A minimal HTTP/1.1 keep-alive GET client on one raw socket, as ``wrk`` or ``curl``
    measure a server: the status line and headers parsed, the ``Content-Length`` body read
    with ``recv_into`` into one preallocated buffer. httpx parses a body in 64 KiB pieces
    in Python, which for a 16 MB body costs about as much as the server's whole answer;
    this client leaves the server's own time (the maps rows' target is about the service)."""

    def __init__(self, url: str, capacity: int = 64 << 20) -> None:
        parsed = urlsplit(url)
        self.host = parsed.netloc
        self.address = (parsed.hostname, parsed.port)
        self.sock: socket.socket | None = None
        self.buffer = bytearray(capacity)

    def _connected(self) -> socket.socket:
        if self.sock is None:
            self.sock = socket.create_connection(self.address)
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return self.sock

    def get(self, target: str) -> tuple[int, memoryview]:
        return self.request("GET", target)

    def request(
        self, method: str, target: str, body: bytes = b"", content_type: str = ""
    ) -> tuple[int, memoryview]:
        """One request (a body with its Content-Length and type); the status and the body read.

        A connection the server closed while it was idle (its keep-alive timeout) is
        opened again and the request sent once more, as keep-alive clients do.
        """
        head_out = f"{method} {target} HTTP/1.1\r\nHost: {self.host}\r\n"
        if body or method != "GET":
            head_out += f"Content-Type: {content_type}\r\nContent-Length: {len(body)}\r\n"
        parts = (head_out.encode() + b"\r\n", body)
        head = bytearray()
        for attempt in (1, 2):
            sock = self._connected()
            try:
                send_parts(sock, parts)
                head = bytearray(sock.recv(1 << 16))
            except (BrokenPipeError, ConnectionResetError):
                head = bytearray()
            if head or attempt == 2:
                break
            self.close()  # closed while idle: once more on a new connection
        while b"\r\n\r\n" not in head:
            if not head:
                raise ConnectionError("the server closed the connection")
            piece = sock.recv(1 << 16)
            if not piece:
                raise ConnectionError("the server closed the connection")
            head += piece
        lines, _, rest = bytes(head).partition(b"\r\n\r\n")
        status = int(lines.split(b" ", 2)[1])
        length = 0
        for line in lines.split(b"\r\n")[1:]:
            name, _, value = line.partition(b":")
            if name.strip().lower() == b"content-length":
                length = int(value)
        view = memoryview(self.buffer)
        view[: len(rest)] = rest
        got = len(rest)
        while got < length:
            n = sock.recv_into(view[got:length])
            if not n:
                raise ConnectionError("the server closed the connection mid-body")
            got += n
        return status, view[:length]

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None


def send_parts(sock: socket.socket, parts: tuple[bytes, ...]) -> None:
    """Send the parts in order with ``sendmsg`` (gather, as wrk sends a body: no copy of
    the body into one message), resuming after a partial send."""
    views = [memoryview(p) for p in parts if p]
    while views:
        sent = sock.sendmsg(views)
        while sent and views:
            if sent >= len(views[0]):
                sent -= len(views.pop(0))
            else:
                views[0], sent = views[0][sent:], 0


def _latency_table(http: httpx.Client, jpeg: bytes) -> list[str]:
    p = profile()
    rows: list[tuple[str, dict[str, Timing], float | None]] = []
    lean = LeanClient(str(http.base_url))
    for map_type in ("float32", "fixed16"):
        params = {"map_type": map_type}
        target = f"/cameras/{CAMERA}/maps?map_type={map_type}"
        tables = build_maps(p.intrinsics, p.model, SIZE, map_type=map_type, valid=False)  # type: ignore[arg-type]
        served = http.get(f"/cameras/{CAMERA}/maps", params=params)  # fills the cache
        served.raise_for_status()
        status, body = lean.get(target)  # the lean client reads the same bytes
        assert status == 200 and bytes(body) == served.content
        assert served.content == npz_bytes(tables)  # and the baseline makes them

        def over_httpx(params: dict[str, str] = params) -> None:
            r = http.get(f"/cameras/{CAMERA}/maps", params=params)
            assert r.status_code == 200 and len(r.content) > 0

        def over_lean(target: str = target, size: int = len(served.content)) -> None:
            status, body = lean.get(target)
            assert status == 200 and len(body) == size

        def local(tables: RemapTables = tables) -> None:
            npz_bytes(tables)

        t = interleaved({"http": over_lean, "httpx": over_httpx, "local": local}, ROUNDS)
        size = f"{len(served.content) / 2**20:.1f} MB"
        rows.append((f"GET maps {map_type} (cache hit), {size}, raw-socket client", t, MAPS_TARGET))
        rows.append(
            (
                f"GET maps {map_type} (cache hit), {size}, httpx client",
                {"http": t["httpx"], "local": t["local"]},
                None,
            )
        )

    tables = build_maps(p.intrinsics, p.model, SIZE)

    def local_image() -> None:
        raw = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_UNCHANGED)
        out = remap_image(raw, tables, cv2.INTER_LINEAR, cv2.BORDER_CONSTANT)  # as the route
        cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, 95])

    def httpx_image() -> None:
        r = http.post(
            f"/cameras/{CAMERA}/undistort", content=jpeg, headers={"Content-Type": "image/jpeg"}
        )
        assert r.status_code == 200

    def lean_image() -> None:
        status, body = lean.request("POST", f"/cameras/{CAMERA}/undistort", jpeg, "image/jpeg")
        assert status == 200 and body[:2] == b"\xff\xd8"

    httpx_image()
    lean_image()
    t = interleaved({"http": lean_image, "httpx": httpx_image, "local": local_image}, IMAGE_ROUNDS)
    lean.close()
    name = f"POST undistort JPEG {len(jpeg) / 2**20:.1f} MB"
    rows.append((f"{name}, raw-socket client", t, IMAGE_TARGET))
    rows.append((f"{name}, httpx client", {"http": t["httpx"], "local": t["local"]}, None))
    lines = [
        "| operation | over HTTP: median (best) | in-process: median (best) | "
        "ratio: median (best) | target |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, t, bound in rows:
        http_t, local_t = t["http"], t["local"]
        ratio = http_t.median / local_t.median
        goal = "-" if bound is None else f"<= {bound}x ({'met' if ratio <= bound else 'missed'})"
        lines.append(
            f"| {name} | {ms(http_t.median)} ({ms(http_t.best)}) | {ms(local_t.median)} "
            f"({ms(local_t.best)}) | {ratio:.2f}x ({http_t.best / local_t.best:.2f}x) | {goal} |"
        )
    return lines


def _mixed_load(url: str, jpeg: bytes) -> list[str]:
    """LOAD_CLIENTS threads for LOAD_SECONDS: cached fixed16 maps, points, corrected JPEGs."""
    points = {"points": np.random.default_rng(1).uniform(0, 1000, (100, 2)).tolist()}
    latencies: dict[str, list[float]] = {"maps": [], "points": [], "undistort": []}
    errors = [0]
    lock = threading.Lock()
    stop = time.monotonic() + LOAD_SECONDS

    def worker(k: int) -> None:
        with httpx.Client(base_url=url, timeout=60) as http:
            i = k
            while time.monotonic() < stop:
                kind = ("maps", "points", "points", "undistort")[i % 4]
                i += 1
                t0 = time.perf_counter()
                if kind == "maps":
                    r = http.get(f"/cameras/{CAMERA}/maps", params={"map_type": "fixed16"})
                elif kind == "points":
                    r = http.post(f"/cameras/{CAMERA}/undistort-points", json=points)
                else:
                    r = http.post(
                        f"/cameras/{CAMERA}/undistort",
                        content=jpeg,
                        headers={"Content-Type": "image/jpeg"},
                    )
                dt = time.perf_counter() - t0
                with lock:
                    latencies[kind].append(dt)
                    errors[0] += r.status_code != 200

    t0 = time.perf_counter()
    threads = [threading.Thread(target=worker, args=(k,)) for k in range(LOAD_CLIENTS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.perf_counter() - t0
    every = sorted(x for v in latencies.values() for x in v)
    lines = [
        f"Mixed load, 2 HTTP workers, {LOAD_CLIENTS} client threads for {LOAD_SECONDS:.0f} s "
        "(1 of 4 requests cached fixed16 maps, 2 of 4 undistort-points of 100 points, "
        "1 of 4 a corrected 1920x1080 JPEG):",
        "",
        "| requests | requests/s | p50 (ms) | p99 (ms) | errors |",
        "|---:|---:|---:|---:|---:|",
        f"| {len(every)} | {len(every) / elapsed:.1f} | {statistics.median(every) * 1e3:.1f} | "
        f"{every[int(0.99 * (len(every) - 1))] * 1e3:.1f} | {errors[0]} |",
        "",
        "| request | count | p50 (ms) | p99 (ms) |",
        "|---|---:|---:|---:|",
    ]
    for kind, values in latencies.items():
        v = sorted(values)
        lines.append(
            f"| {kind} | {len(v)} | {statistics.median(v) * 1e3:.1f} | {v[int(0.99 * (len(v) - 1))] * 1e3:.1f} |"
        )
    return lines


def run() -> str:
    jpeg = cv2.imencode(".jpg", test_image(), [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
    lines = [
        "### Service on loopback (1920x1080, one client, keep-alive)",
        "",
        f"{ROUNDS} interleaved rounds ({IMAGE_ROUNDS} for images); the in-process column is "
        "the same work without HTTP (maps: `np.savez` of the cached arrays, the bytes the "
        "service sends; images: decode + `calib.maps.remap_image` with the same float32 tables, "
        "as the route does, + JPEG encode at quality 95). The maps' target "
        "rows read the body with a raw-socket keep-alive client (bench.bench_service.LeanClient, "
        "as wrk or curl measure a server); the httpx rows, without a target, add httpx's own "
        "parsing of a 12-16 MB body in 64 KiB pieces. Images likewise: the target row posts "
        "with the raw-socket client, the httpx row adds httpx's handling of the 1 MB upload "
        "and answer.",
        "",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        one = start_server(Path(tmp) / "one", JOB_ENV, workers=1)
        try:
            with httpx.Client(base_url=one.url, timeout=60) as http:
                _setup(http)
                for mode in MODES:
                    with contention(mode != MODES[0]):
                        load = load_average()
                        table = _latency_table(http, jpeg)
                    lines += [f"{mode} (load average before: {load}):", "", *table, ""]
        finally:
            one.stop()
        two = start_server(Path(tmp) / "two", JOB_ENV, workers=2)
        try:
            with httpx.Client(base_url=two.url, timeout=60) as http:
                _setup(http)
                for _ in range(8):  # warm both workers' caches
                    http.get(f"/cameras/{CAMERA}/maps", params={"map_type": "fixed16"})
                    http.post(
                        f"/cameras/{CAMERA}/undistort",
                        content=jpeg,
                        headers={"Content-Type": "image/jpeg"},
                    )
            lines += ["", *_mixed_load(two.url, jpeg)]
        finally:
            two.stop()
    return "\n".join(lines)
