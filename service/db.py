"""The database schema (SQLAlchemy 2 declarative tables) and engine set-up.

The tables here are the target of the Alembic migrations in
``service/migrations``; a test checks that the migrated database and this
metadata agree. SQLite runs in WAL mode with foreign keys on; a write
transaction starts with ``BEGIN IMMEDIATE`` so concurrent writers queue on the
busy timeout instead of failing on a lock upgrade.
"""

from __future__ import annotations

import datetime as dt
import sqlite3
import time
from pathlib import Path
from typing import Any

from sqlalchemy import (
    JSON,
    DateTime,
    Engine,
    Float,
    ForeignKey,
    ForeignKeyConstraint,
    Integer,
    LargeBinary,
    String,
    Text,
    create_engine,
    event,
    make_url,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

#: How long a SQLite statement waits for another connection's lock before failing.
SQLITE_BUSY_SECONDS = 60.0
#: execution option that makes a SQLite transaction take the write lock at BEGIN.
BEGIN_IMMEDIATE = "undistort_begin_immediate"
#: execution option for a SQLite connection that runs one read statement: no BEGIN, the
#: statement runs on its own (its own consistent snapshot). PostgreSQL's counterpart is
#: ``isolation_level="AUTOCOMMIT"`` (:attr:`service.store.Store.single_read_engine`).
SINGLE_READ = "undistort_single_read"


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class Base(DeclarativeBase):
    pass


class ServerRow(Base):
    """A running service process; its heartbeat tells others its jobs are alive."""

    __tablename__ = "servers"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    hostname: Mapped[str] = mapped_column(String(255))
    pid: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    heartbeat_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))


class CameraRow(Base):
    __tablename__ = "cameras"
    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    description: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    active_version: Mapped[int | None] = mapped_column(Integer, nullable=True)


class ProfileVersionRow(Base):
    """One immutable, numbered profile of a camera; (camera_id, version) is unique."""

    __tablename__ = "profile_versions"
    camera_id: Mapped[str] = mapped_column(
        String(64), ForeignKey("cameras.id", ondelete="CASCADE"), primary_key=True
    )
    version: Mapped[int] = mapped_column(Integer, primary_key=True)
    document: Mapped[str] = mapped_column(Text)
    sha256: Mapped[str] = mapped_column(String(64))
    source: Mapped[str] = mapped_column(String(32))
    calibration_id: Mapped[str | None] = mapped_column(String(32), nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    #: The version that was active when this one was added (what it replaced).
    previous_version: Mapped[int | None] = mapped_column(Integer, nullable=True)


class VerificationRow(Base):
    """One drift check of a camera against a profile version (``POST /verify``)."""

    __tablename__ = "verifications"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    camera_id: Mapped[str] = mapped_column(
        String(64), ForeignKey("cameras.id", ondelete="CASCADE"), index=True
    )
    profile_version: Mapped[int] = mapped_column(Integer)
    verdict: Mapped[str] = mapped_column(String(16))
    rms: Mapped[float] = mapped_column(Float)
    max_rms_px: Mapped[float | None] = mapped_column(Float, nullable=True)
    input_kind: Mapped[str] = mapped_column(String(16))
    result: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))


class CalibrationRow(Base):
    """A job: queued in the database, claimed by any server with a free worker.

    ``kind`` is ``calibration`` (a new profile version) or ``verification`` (a drift
    check too large to answer at once); both wait in this one queue.
    """

    __tablename__ = "calibrations"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    kind: Mapped[str] = mapped_column(String(16), default="calibration")
    camera_id: Mapped[str] = mapped_column(
        String(64), ForeignKey("cameras.id", ondelete="CASCADE"), index=True
    )
    status: Mapped[str] = mapped_column(String(16), index=True)
    options: Mapped[dict[str, Any]] = mapped_column(JSON)
    input_kind: Mapped[str] = mapped_column(String(16))
    stage: Mapped[str] = mapped_column(String(32), default="")
    progress_done: Mapped[int] = mapped_column(Integer, default=0)
    progress_total: Mapped[int] = mapped_column(Integer, default=0)
    fraction: Mapped[float] = mapped_column(Float, default=0.0)
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    profile_version: Mapped[int | None] = mapped_column(Integer, nullable=True)
    #: The server running the job (None while it is queued).
    server_id: Mapped[str | None] = mapped_column(String(32), nullable=True)
    #: Starts so far; with ``server_id`` it names one claim of the job.
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    #: ``attempts`` when the job was last retried by hand: the reaper's limit on
    #: automatic restarts counts from here (migration 0006).
    attempts_at_retry: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    updated_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    #: When it joined the queue (the queue is first in, first out).
    queued_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    #: When the current attempt started.
    started_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    #: Until when the running job belongs to ``server_id``; renewed by its heartbeat.
    lease_expires_at: Mapped[dt.datetime | None] = mapped_column(
        DateTime(timezone=True), nullable=True
    )


class BlobRow(Base):
    """Uploaded bytes, addressed by their sha256 (stored once however often used)."""

    __tablename__ = "blobs"
    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    size: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class CalibrationInputRow(Base):
    __tablename__ = "calibration_inputs"
    calibration_id: Mapped[str] = mapped_column(
        String(32), ForeignKey("calibrations.id", ondelete="CASCADE"), primary_key=True
    )
    position: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(255))
    sha256: Mapped[str] = mapped_column(String(64), ForeignKey("blobs.sha256"), index=True)


class DetectionRow(Base):
    """Points found in one image (by content) for one target: refits need no re-upload.

    ``target`` is :attr:`calib.targets.base.Target.description`; ``result`` is the
    detection without a name (the names belong to the uploads, which may differ).
    """

    __tablename__ = "detections"
    __table_args__ = (ForeignKeyConstraint(["sha256"], ["blobs.sha256"], ondelete="CASCADE"),)
    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    target: Mapped[str] = mapped_column(String(128), primary_key=True)
    result: Mapped[dict[str, Any]] = mapped_column(JSON)


class PlaneRow(Base):
    """A measurement plane of a camera, named, with the profile version it was estimated with.

    ``document`` is :meth:`calib.planes.Plane.to_dict` (the pose and the view it was
    estimated from, so it can be estimated again); ``options`` how it was estimated
    (thickness, RMS threshold, target); ``history`` its re-estimations, oldest first;
    ``failure`` why the last one gave no pose (the pose is then of ``profile_version``,
    no longer the active one), else None.
    """

    __tablename__ = "planes"
    camera_id: Mapped[str] = mapped_column(
        String(64), ForeignKey("cameras.id", ondelete="CASCADE"), primary_key=True
    )
    name: Mapped[str] = mapped_column(String(64), primary_key=True)
    document: Mapped[dict[str, Any]] = mapped_column(JSON)
    sha256: Mapped[str] = mapped_column(String(64))
    options: Mapped[dict[str, Any]] = mapped_column(JSON)
    profile_version: Mapped[int] = mapped_column(Integer)
    history: Mapped[list[dict[str, Any]]] = mapped_column(JSON)
    failure: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    updated_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))


def _journal_in_wal(cur: Any) -> None:
    """Switch a SQLite file to WAL unless it is already.

    Connections opening one new file at once race for the switch, which needs
    an exclusive lock; the loser can get "database is locked" at once rather
    than after the busy timeout (seen once in CI, in three concurrent
    migrations). It retries until the file is in WAL, within the busy timeout.
    """
    deadline = time.monotonic() + SQLITE_BUSY_SECONDS
    while True:
        try:
            if str(cur.execute("PRAGMA journal_mode").fetchone()[0]).lower() != "wal":
                cur.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(0.01)


def make_engine(url: str) -> Engine:
    """An engine for ``url``; SQLite files get WAL, foreign keys and a busy timeout."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        return create_engine(url, pool_pre_ping=True, pool_size=5, max_overflow=10)
    if parsed.database and parsed.database != ":memory:":
        Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(
        url, connect_args={"timeout": SQLITE_BUSY_SECONDS, "check_same_thread": False}
    )

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, record: Any) -> None:
        dbapi_conn.isolation_level = None  # we issue BEGIN ourselves
        cur = dbapi_conn.cursor()
        # The busy timeout first, so every statement after it waits for a lock instead
        # of failing. The journal mode is kept in the file: switching it takes an
        # exclusive lock, so it is switched only when it is not WAL yet (the first
        # connection to a new file), never by every connection that opens.
        cur.execute(f"PRAGMA busy_timeout={int(SQLITE_BUSY_SECONDS * 1000)}")
        _journal_in_wal(cur)
        cur.execute("PRAGMA foreign_keys=ON")
        cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        options = conn.get_execution_options()
        if options.get(SINGLE_READ, False):
            return
        conn.exec_driver_sql("BEGIN IMMEDIATE" if options.get(BEGIN_IMMEDIATE, False) else "BEGIN")

    return engine
