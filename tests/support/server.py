"""A real ``undistort serve`` on a free loopback port, for tests and benchmarks.

The fault, fuzz, browser and README tests and the load benchmark all run the
installed command as a subprocess (127.0.0.1 only) and wait for ``/readyz``.
"""

from __future__ import annotations

import os
import resource
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[2]
#: The installed ``undistort`` command of this interpreter's environment.
UNDISTORT = str(Path(sys.executable).parent / "undistort")


def wait_for(predicate: Any, timeout: float, what: str, interval: float = 0.1) -> Any:
    """Poll ``predicate()`` until it returns a truthy value; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout}s waiting for {what}")
        time.sleep(interval)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Server:
    url: str
    proc: subprocess.Popen[bytes]
    log: Path

    def client(self, **kw: Any) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=60.0, **kw)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)


def _address_space(limit: int | None) -> Callable[[], None] | None:
    """A ``preexec_fn`` capping the server's address space (its children inherit it)."""
    if limit is None:
        return None
    return lambda: resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def start_server(
    tmp: Path,
    env: dict[str, str],
    workers: int = 1,
    timeout: float = 60.0,
    address_space: int | None = None,
) -> Server:
    """``undistort serve`` on a free loopback port, waited for until /readyz answers.

    ``address_space`` (bytes) caps each of its processes' memory (``RLIMIT_AS``), so a
    request that would take too much fails there instead of taking the machine down.
    """
    port = free_port()
    tmp.mkdir(parents=True, exist_ok=True)
    log = tmp / f"server-{port}.log"
    full_env = {**os.environ, "UNDISTORT_DATA_DIR": str(tmp / "data"), **env}
    with log.open("wb") as fh:
        proc = subprocess.Popen(
            [
                UNDISTORT,
                "serve",
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--workers",
                str(workers),
                "--log-level",
                "warning",
            ],
            cwd=ROOT,
            env=full_env,
            stdout=fh,
            stderr=subprocess.STDOUT,
            preexec_fn=_address_space(address_space),
        )
    server = Server(f"http://127.0.0.1:{port}", proc, log)

    def ready() -> bool:
        if proc.poll() is not None:
            raise AssertionError(f"server exited with {proc.returncode}:\n{log.read_text()}")
        try:
            return httpx.get(f"{server.url}/readyz", timeout=2.0).status_code == 200
        except httpx.HTTPError:
            return False

    try:
        wait_for(ready, timeout, "the server to become ready", 0.2)
    except BaseException:
        server.stop()
        raise
    return server


@contextmanager
def serving(
    tmp: Path, env: dict[str, str], workers: int = 1, address_space: int | None = None
) -> Iterator[Server]:
    """``start_server`` for the length of a ``with`` block: stopped however the block ends."""
    server = start_server(tmp, env, workers, address_space=address_space)
    try:
        yield server
    finally:
        server.stop()
