"""``python -m bench.load [SECONDS]`` (``make load``): a bounded mixed load on loopback.

``undistort serve --workers 2`` (SQLite in a temporary directory, maps cache
limited to :data:`CACHE_BYTES`) gets, from :data:`CLIENTS` client threads for a
fixed time, a fixed mix: cached maps (fixed16 and float32 of a 1920x1080
piecewise profile), undistort-points of 100 points, and corrected 1920x1080
JPEGs, while one more thread runs calibrations of another camera back to back
in the job pool. Every request goes to 127.0.0.1; each thread stops at the
deadline or after :data:`MAX_REQUESTS`, and the last calibration is waited for
with a deadline.

Printed and written to docs/benchmarks.md (section ``load``): requests/s, p50
and p99 latency, errors, and the peak memory (VmHWM) of each HTTP worker
process against a bound of four terms:

- the service's code and libraries before any request (Python, numpy, OpenCV,
  numba, scipy, FastAPI, SQLAlchemy): measured in the same run, as the resident
  size of a fresh interpreter that has imported ``service.main``
  (:func:`import_baseline`), because it depends on the installed library
  versions;
- the maps cache limit :data:`CACHE_BYTES`;
- the table pool's limit :data:`POOL_BYTES` (calib.maps.pool: dropped tables kept
  for reuse);
- :data:`MARGIN_BYTES`: the numerical code loaded on first use (numba's
  compiled kernels) and the transient arrays of the requests in flight (a
  1920x1080 map build and a decoded, remapped and encoded image are some tens of
  MB each, a few at once). What each term measured is in docs/benchmarks.md
  ("Figures behind the code").

tests/service/test_load.py runs a few seconds of it and asserts zero errors and
that bound.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import httpx
import numpy as np

from bench.bench_service import CAMERA, profile, test_image
from bench.report import write_section
from tests.support import boards
from tests.support.procs import children, command_line, descendants, memory_bytes
from tests.support.server import Server, start_server

SECONDS = 20.0
CLIENTS = 4
HTTP_WORKERS = 2
CACHE_BYTES = 128 * 2**20
POOL_BYTES = 64 * 2**20
MARGIN_BYTES = 192 * 2**20
MAX_REQUESTS = 100_000  # per client thread, whatever the time
CALIBRATION_CAMERA = "load-calib"
CALIBRATION_TIMEOUT = 300.0

KINDS = ("maps fixed16", "points", "maps float32", "undistort", "points")


@dataclass
class LoadResult:
    seconds: float
    latencies: dict[str, list[float]] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)
    calibrations: int = 0
    worker_peaks: list[int] = field(default_factory=list)
    tree_rss: int = 0
    baseline_bytes: int = 0
    cache_bytes: int = CACHE_BYTES
    pool_bytes: int = POOL_BYTES
    margin_bytes: int = MARGIN_BYTES

    @property
    def requests(self) -> int:
        return sum(len(v) for v in self.latencies.values())

    @property
    def memory_bound(self) -> int:
        """Most bytes a worker may have resident at its peak."""
        return self.baseline_bytes + self.cache_bytes + self.pool_bytes + self.margin_bytes

    @property
    def memory_ok(self) -> bool:
        return all(peak <= self.memory_bound for peak in self.worker_peaks)


def import_baseline() -> int:
    """Resident bytes of a fresh interpreter that has imported the service, nothing run yet."""
    code = (
        "import os, service.main; from tests.support.procs import memory_bytes; "
        "print(memory_bytes(os.getpid()))"
    )
    root = Path(__file__).resolve().parent.parent
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True
    )
    return int(done.stdout.split()[-1])


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * (len(ordered) - 1) + 0.5))]


def http_workers(server: Server) -> list[int]:
    """The uvicorn worker processes (children of the supervisor, not its resource tracker)."""
    return [p for p in children(server.proc.pid) if "resource_tracker" not in command_line(p)]


def _requests(jpeg: bytes) -> dict[str, Callable[[httpx.Client], httpx.Response]]:
    points = {"points": np.random.default_rng(1).uniform(0, 1900, (100, 2)).tolist()}
    return {
        "maps fixed16": lambda h: h.get(f"/cameras/{CAMERA}/maps", params={"map_type": "fixed16"}),
        "maps float32": lambda h: h.get(
            f"/cameras/{CAMERA}/maps", params={"map_type": "float32", "alpha": 0.5}
        ),
        "points": lambda h: h.post(f"/cameras/{CAMERA}/undistort-points", json=points),
        "undistort": lambda h: h.post(
            f"/cameras/{CAMERA}/undistort", content=jpeg, headers={"Content-Type": "image/jpeg"}
        ),
    }


def _clients(url: str, jpeg: bytes, seconds: float, result: LoadResult, at_least: int) -> None:
    calls = _requests(jpeg)
    lock = threading.Lock()
    deadline = time.monotonic() + seconds

    def client(k: int) -> None:
        with httpx.Client(base_url=url, timeout=60.0) as http:
            for i in range(MAX_REQUESTS):
                if i >= at_least and time.monotonic() >= deadline:
                    return
                kind = KINDS[(i + k) % len(KINDS)]
                t0 = time.perf_counter()
                try:
                    r = calls[kind](http)
                    problem = (
                        None if r.status_code == 200 else f"{kind}: {r.status_code} {r.text[:200]}"
                    )
                except httpx.HTTPError as exc:
                    problem = f"{kind}: {type(exc).__name__}: {exc}"
                elapsed = time.perf_counter() - t0
                with lock:
                    result.latencies.setdefault(kind, []).append(elapsed)
                    if problem:
                        result.errors.append(problem)

    threads = [threading.Thread(target=client, args=(k,)) for k in range(CLIENTS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()


def _calibrations(url: str, stop: threading.Event, result: LoadResult) -> None:
    """Calibrate CALIBRATION_CAMERA again and again until ``stop``; the last one is finished."""
    upload = [("images", (n, b, "image/png")) for n, b in boards.board_pngs()]
    form = {"pattern": "9x6", "square_size": "1.0", "model": "r2r4"}
    with httpx.Client(base_url=url, timeout=60.0) as http:
        while True:
            r = http.post(f"/cameras/{CALIBRATION_CAMERA}/calibrations", files=upload, data=form)
            if r.status_code != 202:
                result.errors.append(f"calibration: {r.status_code} {r.text[:200]}")
                return
            cid = r.json()["calibration_id"]
            deadline = time.monotonic() + CALIBRATION_TIMEOUT
            while True:
                job = http.get(f"/calibrations/{cid}").json()
                if job["status"] in ("succeeded", "failed"):
                    break
                if time.monotonic() > deadline:
                    result.errors.append(
                        f"calibration {cid}: not finished in {CALIBRATION_TIMEOUT} s"
                    )
                    return
                stop.wait(0.25)  # polling interval (the job runs in another process)
            if job["status"] != "succeeded":
                result.errors.append(f"calibration {cid}: {job['error']}")
                return
            result.calibrations += 1
            if stop.is_set():
                return


def _setup(server: Server, jpeg: bytes) -> None:
    with server.client() as http:
        for camera in (CAMERA, CALIBRATION_CAMERA):
            http.post("/cameras", json={"id": camera}).raise_for_status()
        http.put(f"/cameras/{CAMERA}/profile", content=profile().to_json()).raise_for_status()
    calls = _requests(jpeg)
    for _ in range(2 * HTTP_WORKERS):  # new connections, so most likely every worker warms up
        with server.client() as http:
            for call in calls.values():
                call(http).raise_for_status()


def run_load(seconds: float = SECONDS, at_least: int = 0) -> LoadResult:
    """Start the server, run the load for ``seconds``, stop the server; the figures.

    Each client thread sends at least ``at_least`` requests whatever the time (a test's
    short run still sends every kind on a machine too busy to start them in time).
    """
    jpeg = cv2.imencode(".jpg", test_image(), [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
    with tempfile.TemporaryDirectory() as tmp:
        env = {
            "UNDISTORT_MAP_CACHE_BYTES": str(CACHE_BYTES),
            "UNDISTORT_TABLE_POOL_BYTES": str(POOL_BYTES),
            "UNDISTORT_JOB_WORKERS": "1",
        }
        server = start_server(Path(tmp), env, workers=HTTP_WORKERS)
        try:
            _setup(server, jpeg)
            result = LoadResult(seconds, baseline_bytes=import_baseline())
            stop = threading.Event()
            background = threading.Thread(target=_calibrations, args=(server.url, stop, result))
            background.start()
            t0 = time.perf_counter()
            try:
                _clients(server.url, jpeg, seconds, result, at_least)
            finally:
                result.seconds = time.perf_counter() - t0
                stop.set()
                background.join(CALIBRATION_TIMEOUT + 60)
            result.worker_peaks = [memory_bytes(p, "VmHWM") for p in http_workers(server)]
            tree = [server.proc.pid, *descendants(server.proc.pid)]
            result.tree_rss = sum(memory_bytes(p) for p in tree)
        finally:
            server.stop()
    return result


def report(r: LoadResult) -> str:
    every = [x for v in r.latencies.values() for x in v]
    mib = 2**20
    lines = [
        f"### Mixed load: {HTTP_WORKERS} HTTP workers, {CLIENTS} client threads, {r.seconds:.0f} s",
        "",
        f"Loopback, keep-alive; the mix per client is {', '.join(KINDS)} in turn (1920x1080 "
        "piecewise profile, cached maps, 100 points, a 1 MB JPEG), while calibrations of "
        f"six 640x480 boards run back to back in the job pool ({r.calibrations} finished).",
        "",
        "| requests | requests/s | p50 (ms) | p99 (ms) | errors |",
        "|---:|---:|---:|---:|---:|",
        f"| {len(every)} | {len(every) / r.seconds:.1f} | {statistics.median(every) * 1e3:.1f} | "
        f"{percentile(every, 0.99) * 1e3:.1f} | {len(r.errors)} |",
        "",
        "| request | count | p50 (ms) | p99 (ms) |",
        "|---|---:|---:|---:|",
    ]
    for kind, values in sorted(r.latencies.items()):
        lines.append(
            f"| {kind} | {len(values)} | {statistics.median(values) * 1e3:.1f} | "
            f"{percentile(values, 0.99) * 1e3:.1f} |"
        )
    peaks = ", ".join(f"{p / mib:.0f}" for p in r.worker_peaks)
    lines += [
        "",
        f"Memory: peak resident size of each HTTP worker {peaks} MiB, bound: the service "
        f"imported {r.baseline_bytes / mib:.0f} MiB + maps cache limit "
        f"{r.cache_bytes / mib:.0f} MiB + table pool limit {r.pool_bytes / mib:.0f} MiB + margin "
        f"{r.margin_bytes / mib:.0f} MiB = {r.memory_bound / mib:.0f} MiB "
        f"({'kept' if r.memory_ok else 'EXCEEDED'}); whole process tree (supervisor, workers, "
        f"job pool) {r.tree_rss / mib:.0f} MiB resident at the end.",
    ]
    if r.errors:
        lines += ["", "Errors (first 5):", *[f"- {e}" for e in r.errors[:5]]]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    seconds = float(argv[0]) if argv else SECONDS
    result = run_load(seconds)
    section = report(result)
    print(section, flush=True)
    write_section("load", section)
    return 0 if not result.errors and result.memory_ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
