"""Fixtures of the service tests: stores on SQLite and PostgreSQL, apps, a real server.

PostgreSQL is the server on 127.0.0.1:5432 (database ``test``, trust auth);
each test gets its own schema (via ``search_path``), dropped afterwards.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from service.main import create_app
from service.migrations import upgrade
from service.settings import Settings
from service.store import Store
from tests.service import boards

PG_ADMIN_URL = os.environ.get(
    "UNDISTORT_TEST_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)
ROOT = Path(__file__).resolve().parents[2]
#: The installed ``undistort`` command of this interpreter's environment.
UNDISTORT = str(Path(sys.executable).parent / "undistort")
BACKENDS = ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)]


@pytest.fixture(scope="session")
def pg_admin() -> Iterator[Any]:
    engine = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    yield engine
    engine.dispose()


@pytest.fixture
def pg_url(pg_admin: Any) -> Iterator[str]:
    """A URL whose tables live in a fresh schema of the test database."""
    schema = f"ut_{uuid.uuid4().hex[:16]}"
    with pg_admin.connect() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    # application_name marks every connection of this test, so leftovers can be ended
    yield f"{PG_ADMIN_URL}?options=-csearch_path%3D{schema}&application_name={schema}"
    with pg_admin.connect() as conn:
        conn.execute(
            text(
                "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                "WHERE application_name = :name AND pid <> pg_backend_pid()"
            ),
            {"name": schema},
        )
        conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))


@pytest.fixture(params=BACKENDS)
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'store.sqlite3'}"
    return str(request.getfixturevalue("pg_url"))


@pytest.fixture
def store(db_url: str) -> Iterator[Store]:
    s = Store(db_url)
    upgrade(s.engine)
    yield s
    s.close()


def make_settings(tmp_path: Path, url: str | None = None, **overrides: Any) -> Settings:
    values: dict[str, Any] = {
        "data_dir": tmp_path / "data",
        "database_url": url,
        "job_workers": 1,
        "heartbeat_seconds": 0.5,
        **overrides,
    }
    return Settings(**values)


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return make_settings(tmp_path)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        yield c


@pytest.fixture(scope="session")
def board_images() -> list[tuple[str, bytes]]:
    """Six rendered 640x480 checkerboard PNGs through the true lens of tests/service/boards.py."""
    return boards.board_pngs()


# -- waiting, snapshots --------------------------------------------------------------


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


def wait_job(get: Any, cid: str, timeout: float = 120.0) -> dict[str, Any]:
    """Poll ``GET /calibrations/{cid}`` (``get`` is client.get) until the job has finished."""

    def finished() -> dict[str, Any] | None:
        body = get(f"/calibrations/{cid}").json()
        return body if body["status"] in ("succeeded", "failed") else None

    result: dict[str, Any] = wait_for(finished, timeout, f"calibration {cid}", 0.2)
    return result


def snapshot(store: Store) -> dict[str, list[tuple[Any, ...]]]:
    """Every row of every table except the servers' heartbeats (for store-unchanged checks)."""
    from service.db import Base

    out = {}
    with store.engine.connect() as conn:
        for name, table in Base.metadata.tables.items():
            if name == "servers":
                continue
            rows = conn.execute(table.select()).all()
            out[name] = sorted((tuple(r) for r in rows), key=repr)
    return out


# -- a real server -------------------------------------------------------------------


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


def start_server(tmp: Path, env: dict[str, str], workers: int = 1, timeout: float = 60.0) -> Server:
    """``undistort serve`` on a free loopback port, waited for until /readyz answers."""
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
