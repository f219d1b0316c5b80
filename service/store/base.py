"""What every part of the store shares: the engine, its transactions, the camera lock."""

from __future__ import annotations

import datetime as dt
import hashlib
import socket
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

from sqlalchemy import Engine, select, text
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from service.db import BEGIN_IMMEDIATE, SINGLE_READ, CameraRow, make_engine
from service.errors import NotFoundError

T = TypeVar("T")


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def aware(t: dt.datetime) -> dt.datetime:
    """SQLite drops the time zone; every stored time is UTC."""
    return t if t.tzinfo else t.replace(tzinfo=dt.UTC)


def camera_row(s: Session, camera_id: str, lock: bool = False) -> CameraRow:
    """The camera's row (locked with ``lock``: every write that numbers versions or
    counts a camera's jobs takes this lock first); NotFoundError if there is none."""
    query = select(CameraRow).where(CameraRow.id == camera_id)
    if lock:
        query = query.with_for_update()
    row = s.scalars(query).one_or_none()
    if row is None:
        raise NotFoundError(f"camera {camera_id!r} not found")
    return row


class StoreBase:
    """The engine and the three ways of using it: a read, a write, a retried write."""

    def __init__(self, url: str, engine: Engine | None = None, host: str = "") -> None:
        self.url = url
        #: The name this process's servers register under (default: the host name).
        self.host = host or socket.gethostname()
        self.engine = engine or make_engine(url)
        self._write_engine = self.engine.execution_options(**{BEGIN_IMMEDIATE: True})
        self.is_postgres = self.engine.dialect.name == "postgresql"
        #: For one read statement, which is its own consistent snapshot: no transaction
        #: around it (on PostgreSQL that is two round trips of three, BEGIN and ROLLBACK).
        self.single_read_engine = self.engine.execution_options(
            **({"isolation_level": "AUTOCOMMIT"} if self.is_postgres else {SINGLE_READ: True})
        )

    def close(self) -> None:
        self.engine.dispose()

    @contextmanager
    def _read(self) -> Iterator[Session]:
        with Session(self.engine, expire_on_commit=False) as s, s.begin():
            yield s

    @contextmanager
    def _write(self) -> Iterator[Session]:
        with Session(self._write_engine, expire_on_commit=False) as s, s.begin():
            yield s

    def _transact(self, work: Callable[[Session], T], retries: int = 5) -> T:
        """Run ``work`` in one write transaction; from the start again when it lost a race
        on a unique key (a version number, an uploaded blob) to a concurrent writer."""
        for attempt in range(retries):
            try:
                with self._write() as s:
                    return work(s)
            except IntegrityError:
                if attempt == retries - 1:
                    raise
        raise AssertionError("unreachable")

    def ping(self) -> None:
        with self.engine.connect() as conn:
            conn.execute(text("SELECT 1"))
