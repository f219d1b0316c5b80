"""Alembic migrations, shipped inside the package and applied at start-up.

:func:`upgrade` runs them on an engine under a lock (a PostgreSQL advisory
lock; SQLite's write lock via ``BEGIN IMMEDIATE``), so several server
processes starting at once migrate the database exactly once. On SQLite the
foreign keys are off while migrating and checked before the commit: SQLite
changes a column by copying its table (alembic's batch mode), and dropping the
old copy would delete every row that references it (``ON DELETE CASCADE``: the
inputs of all stored jobs when ``calibrations`` is copied).

A revision is a module ``versions/NNNN_what.py`` (``alembic revision -m ...``
writes one from ``script.py.mako``): a docstring saying what changes and why,
``revision = "NNNN"``, ``down_revision`` (the one before), and ``upgrade()`` and
``downgrade()``, each taking the schema and the rows stored so far one step up or
down on SQLite and PostgreSQL alike. ``branch_labels`` and ``depends_on`` are left
out (alembic reads a missing one as None). The operations several revisions make
are in :mod:`service.migrations.ops` (``TZ``, ``owned_by``, ``add_filled_column``,
``drop_columns``); one only a single revision needs stays in it, as a function
where its upgrade and downgrade are the same step both ways (0004's ``_rename``).
``tests/service/test_migrations.py`` walks every revision down and up again.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import Connection, Engine, text

from service.db import BEGIN_IMMEDIATE

HERE = Path(__file__).resolve().parent
#: Arbitrary key of the advisory lock held while migrating PostgreSQL.
_PG_LOCK_KEY = 0x756E6469  # "undi"


def alembic_config() -> Config:
    cfg = Config(str(HERE / "alembic.ini"))
    cfg.set_main_option("script_location", str(HERE))
    return cfg


@contextmanager
def migrating(engine: Engine) -> Iterator[Connection]:
    """A connection in the one write transaction a migration runs in: under the lock,
    on SQLite with the foreign keys off (a pragma that only applies outside a
    transaction) and checked before the commit."""
    with engine.execution_options(**{BEGIN_IMMEDIATE: True}).connect() as conn:
        sqlite = conn.dialect.name == "sqlite"
        if sqlite:
            _sqlite_foreign_keys(conn, "OFF")
        try:
            with conn.begin():
                if conn.dialect.name == "postgresql":
                    conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": _PG_LOCK_KEY})
                yield conn
                if sqlite and (broken := conn.exec_driver_sql("PRAGMA foreign_key_check").all()):
                    raise RuntimeError(f"the migration broke foreign keys: {broken[:5]}")
        finally:
            if sqlite:
                _sqlite_foreign_keys(conn, "ON")


def _sqlite_foreign_keys(conn: Connection, state: str) -> None:
    # on the driver's connection: SQLAlchemy's own execute would begin a transaction first
    driver = conn.connection.driver_connection
    assert driver is not None
    driver.execute(f"PRAGMA foreign_keys={state}")


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Bring the database to ``revision`` (idempotent)."""
    with migrating(engine) as conn:
        cfg = alembic_config()
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, revision)
