"""Fixtures of the service tests: stores on SQLite and PostgreSQL, apps, a real server.

PostgreSQL is the server on 127.0.0.1:5432 (database ``test``, trust auth), or a
private cluster when that one does not answer; each test gets its own schema (via
``search_path``), dropped afterwards. No test stops or reconfigures that server.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from service.main import create_app
from service.migrations import upgrade
from service.settings import Settings
from service.store import Store
from tests.support import boards
from tests.support.hardening import ADMIN, BOUNDS_ENV, HEADER_TIMEOUT, ROLES_ENV, bearer
from tests.support.hardening import CAM as HARD_CAM
from tests.support.postgres import answers, private_cluster, server_bindir
from tests.support.server import Server, serving
from tests.support.service import CAM, PG_ADMIN_URL, make_settings, snapshot, store_of

BACKENDS = ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)]


@pytest.fixture(scope="session")
def pg_server() -> Iterator[str]:
    """The URL of the PostgreSQL database the tests make their schemas in.

    The machine's server (``UNDISTORT_TEST_PG_URL``, default 127.0.0.1:5432
    database ``test``) when it answers; otherwise a private cluster made from the
    installed server binaries for this session (tests.support.postgres), so a
    machine without a running server still runs every test.
    """
    if answers(PG_ADMIN_URL):
        yield PG_ADMIN_URL
        return
    if server_bindir() is None:
        pytest.skip(
            f"PostgreSQL does not answer at {PG_ADMIN_URL} and no server binaries are "
            "installed: install Debian's postgresql package (apt-get install postgresql) "
            "or set UNDISTORT_TEST_PG_URL"
        )
    with private_cluster() as cluster:
        yield cluster.url


@pytest.fixture(scope="session")
def pg_admin(pg_server: str) -> Iterator[Any]:
    engine = create_engine(pg_server, isolation_level="AUTOCOMMIT")
    yield engine
    engine.dispose()


@pytest.fixture
def pg_url(pg_admin: Any) -> Iterator[str]:
    """A URL whose tables live in a fresh schema of the test database."""
    schema = f"ut_{uuid.uuid4().hex[:16]}"
    with pg_admin.connect() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    # application_name marks every connection of this test, so leftovers can be ended
    base = pg_admin.url.render_as_string(hide_password=False)
    yield f"{base}?options=-csearch_path%3D{schema}&application_name={schema}"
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


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return make_settings(tmp_path)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        yield c


@pytest.fixture(scope="session")
def board_images() -> list[tuple[str, bytes]]:
    """Six rendered 640x480 checkerboard PNGs through the true lens of tests.support.boards."""
    return boards.board_pngs()


@pytest.fixture
def camera(client: TestClient) -> str:
    """The camera ``CAM`` holding the true profile of tests.support.boards."""
    assert client.post("/cameras", json={"id": CAM, "description": "left"}).status_code == 201
    assert (
        client.put(f"/cameras/{CAM}/profile", content=boards.true_profile().to_json()).status_code
        == 201
    )
    return CAM


@pytest.fixture
def unchanged(client: TestClient) -> Iterator[None]:
    """Fails the test if the store changed (the request under test must have had no effect)."""
    before = snapshot(store_of(client))
    yield
    assert snapshot(store_of(client)) == before


@pytest.fixture(scope="package")
def roles(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A real server with a token list per role and a camera with a profile (the
    test_hardening_* modules share it)."""
    with serving(tmp_path_factory.mktemp("roles"), ROLES_ENV) as server:
        with server.client(headers=bearer(ADMIN)) as http:
            assert http.post("/cameras", json={"id": HARD_CAM}).status_code == 201
            doc = boards.true_profile().to_json()
            assert http.put(f"/cameras/{HARD_CAM}/profile", content=doc).status_code == 201
        yield server


@pytest.fixture(scope="package")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A real server with short head deadlines and small connection bounds."""
    env = {**BOUNDS_ENV, "UNDISTORT_HEADER_TIMEOUT_SECONDS": str(HEADER_TIMEOUT)}
    with serving(tmp_path_factory.mktemp("guarded"), env) as server:
        yield server
