"""Opening the store at start-up, with a failure said in one line.

A server that cannot start says so once, naming what it could not use (the data
directory or SQLite file, or the database host) and why: ``undistort serve`` checks
this before it starts uvicorn (:func:`preflight`), and the application's lifespan
opens its store the same way (:func:`open_store`).
"""

from __future__ import annotations

import os
from pathlib import Path

from sqlalchemy.engine import make_url
from sqlalchemy.exc import SQLAlchemyError

from service.migrations import upgrade
from service.settings import Settings
from service.store import Store

#: The longest reason quoted from a driver's message.
MAX_REASON = 300


class StartupError(RuntimeError):
    """The server cannot start; the message is one line that says what to fix."""


def open_store(settings: Settings) -> Store:
    """The store of ``settings`` with its migrations applied.

    Raises:
        StartupError: the data directory or database cannot be used.
    """
    store = None
    try:
        store = Store(settings.url, host=settings.instance_name)
        upgrade(store.engine)
    except OSError as exc:
        reason = _dir_problem(settings) or exc.strerror or str(exc)
        raise StartupError(f"{_where(settings)}: {reason}") from exc
    except SQLAlchemyError as exc:
        if store is not None:
            store.close()
        reason = _reason(exc)
        problem = _dir_problem(settings)
        raise StartupError(
            f"{_where(settings)}: {problem} ({reason})"
            if problem
            else f"{_where(settings)}: {reason}"
        ) from exc
    return store


def preflight(settings: Settings) -> None:
    """Open the store once and close it; a :class:`StartupError` says what is wrong."""
    open_store(settings).close()


def _where(settings: Settings) -> str:
    """What the server could not use, named as the operator configured it."""
    url = make_url(settings.url)
    if url.get_backend_name() == "sqlite":
        path = Path(url.database or "")
        if settings.database_url:
            return f"cannot use the SQLite database {path} (UNDISTORT_DATABASE_URL)"
        return (
            f"cannot use the data directory {settings.data_dir.resolve()} "
            f"(UNDISTORT_DATA_DIR; database {path.name})"
        )
    where = f"{url.host or 'localhost'}:{url.port or 'default port'}"
    return f"cannot use the database {url.database or ''} at {where} (UNDISTORT_DATABASE_URL)"


def _dir_problem(settings: Settings) -> str | None:
    """What is wrong with the directory of the SQLite file, if something is."""
    url = make_url(settings.url)
    if url.get_backend_name() != "sqlite" or not url.database:
        return None
    directory = Path(url.database).parent
    for path in (directory, *directory.parents):  # the nearest one that exists
        if path.exists():
            break
    if not path.is_dir():
        return f"{path} is not a directory"
    if not os.access(path, os.W_OK):
        return f"{path} is not writable by this user (uid {os.getuid()})"
    return None


def _reason(exc: SQLAlchemyError) -> str:
    """The driver's own first line (SQLAlchemy's adds the statement and a link)."""
    orig = getattr(exc, "orig", None)
    text = str(orig if orig is not None else exc).strip().splitlines()
    line = text[0] if text else type(exc).__name__
    return line[:MAX_REASON]
