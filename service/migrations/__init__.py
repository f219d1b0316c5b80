"""Alembic migrations, shipped inside the package and applied at start-up.

:func:`upgrade` runs them on an engine under a lock (a PostgreSQL advisory
lock; SQLite's write lock via ``BEGIN IMMEDIATE``), so several server
processes starting at once migrate the database exactly once.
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
