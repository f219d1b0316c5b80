"""Shared test fixtures and session checks.

In CI (``CI`` set) a skipped test is a failure: every test here is required,
including those on ../shared/data and the PostgreSQL server.

Tests never stop, restart or reconfigure a server they did not start: the shared
PostgreSQL server's start time is read before and after the session, and a
session that changed it fails.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# No per-example deadline: the first example of a test pays numba's compile time,
# and these machines are shared. Example counts are set per test.
settings.register_profile("project", deadline=None)
settings.load_profile("project")

ROOT = Path(__file__).resolve().parent.parent
SHARED_DATA = ROOT.parent / "shared" / "data"
_PG_STARTED = pytest.StashKey[str | None]()


def _shared_pg_start_time() -> str | None:
    """``pg_postmaster_start_time()`` of the shared test server, None if it does not answer."""
    from sqlalchemy import create_engine, text

    from tests.support.service import PG_ADMIN_URL

    engine = create_engine(PG_ADMIN_URL, connect_args={"connect_timeout": 2})
    try:
        with engine.connect() as conn:
            return str(conn.execute(text("SELECT pg_postmaster_start_time()")).scalar())
    except Exception:
        return None
    finally:
        engine.dispose()


def pytest_sessionstart(session: pytest.Session) -> None:
    session.config.stash[_PG_STARTED] = _shared_pg_start_time()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    before = session.config.stash.get(_PG_STARTED, None)
    if before is None:
        return
    after = _shared_pg_start_time()
    if after != before:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        message = (
            f"the shared PostgreSQL server was restarted or stopped during the tests "
            f"(started {before}, now {after}); tests must use tests.support.postgres instead"
        )
        if reporter is not None:
            reporter.write_line(message, red=True)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data relative to the project root (real data nobody here wrote)."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not found at {SHARED_DATA}")
    return SHARED_DATA


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):  # type: ignore[no-untyped-def]
    outcome = yield
    report = outcome.get_result()
    if os.environ.get("CI") and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        report.longrepr = f"test skipped in CI, where every test is required: {report.longrepr}"
