"""Alembic migrations, shipped inside the package and applied at start-up.

:func:`upgrade` runs them on an engine under a lock (a PostgreSQL advisory
lock; SQLite's write lock via ``BEGIN IMMEDIATE``), so several server
processes starting at once migrate the database exactly once.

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

from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, text

from service.db import BEGIN_IMMEDIATE

HERE = Path(__file__).resolve().parent
#: Arbitrary key of the advisory lock held while migrating PostgreSQL.
_PG_LOCK_KEY = 0x756E6469  # "undi"


def alembic_config() -> Config:
    cfg = Config(str(HERE / "alembic.ini"))
    cfg.set_main_option("script_location", str(HERE))
    return cfg


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Bring the database to ``revision`` (idempotent)."""
    cfg = alembic_config()
    with engine.execution_options(**{BEGIN_IMMEDIATE: True}).begin() as conn:
        if conn.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": _PG_LOCK_KEY})
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, revision)
