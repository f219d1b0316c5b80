"""Fixtures of the service tests: stores on SQLite and PostgreSQL, apps, a real server.

PostgreSQL is the server on 127.0.0.1:5432 (database ``test``, trust auth);
each test gets its own schema (via ``search_path``), dropped afterwards.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from bench import boards
from bench.server import wait_for
from service.main import create_app
from service.migrations import upgrade
from service.settings import Settings
from service.store import Store

PG_ADMIN_URL = os.environ.get(
    "UNDISTORT_TEST_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)
ROOT = Path(__file__).resolve().parents[2]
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
    """Six rendered 640x480 checkerboard PNGs through the true lens of bench/boards.py."""
    return boards.board_pngs()


# -- waiting, snapshots --------------------------------------------------------------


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
