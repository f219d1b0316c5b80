"""Helpers of the service tests: settings, waiting for jobs, store snapshots, error checks, images.

Fixtures live in tests/service/conftest.py; the plain functions and constants
they and the test modules share live here, so no test module imports another.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from fastapi.testclient import TestClient

from service.settings import Settings
from service.store import Store
from tests.support import boards
from tests.support.server import wait_for

ROOT = Path(__file__).resolve().parents[2]
#: The shared PostgreSQL server's test database (trust auth); tests only ever make schemas in it.
PG_ADMIN_URL = os.environ.get(
    "UNDISTORT_TEST_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)
#: The camera of the ``camera`` fixture (it holds the true profile of tests.support.boards).
CAM = "line3-cam1"
#: The form fields of a checkerboard calibration of tests.support.boards' photographs.
FORM = {"pattern": "9x6", "square_size": "1.0"}


def make_settings(tmp_path: Path, url: str | None = None, **overrides: Any) -> Settings:
    values: dict[str, Any] = {
        "data_dir": tmp_path / "data",
        "database_url": url,
        "job_workers": 1,
        "heartbeat_seconds": 0.5,
        # long enough that a loaded machine's stall of the heartbeat never expires a
        # running job's lease (a test of expiry sets its own)
        "job_lease_seconds": 10.0,
        "job_poll_seconds": 0.2,
        **overrides,
    }
    return Settings(**values)


def store_of(client: TestClient) -> Store:
    store: Store = client.app.state.store  # type: ignore[attr-defined]
    return store


def wait_job(
    get: Any, job: str, status: str | None = None, timeout: float = 120.0
) -> dict[str, Any]:
    """Poll a job until it has ended (or, given ``status``, until it reads ``status``); its body.

    The one way the tests wait for a job. ``get`` is ``client.get`` of a TestClient or an
    httpx client; ``job`` is a calibration id (``/calibrations/{job}`` is polled) or a
    job's path, such as a verification's ``Location``. Fails after ``timeout`` s naming
    the job and the state waited for. A passing state (``running``) is looked for
    every 0.05 s, an end every 0.2 s.
    """
    path = job if job.startswith("/") else f"/calibrations/{job}"

    def reached() -> dict[str, Any] | None:
        body: dict[str, Any] = get(path).json()
        if status is None:
            return body if body["status"] not in ("queued", "running") else None
        return body if body["status"] == status else None

    what = f"{path} to be {status}" if status else f"{path} to end"
    result: dict[str, Any] = wait_for(reached, timeout, what, 0.05 if status else 0.2)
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


def assert_error(response: Any, status: int, code: str, *words: str) -> dict[str, Any]:
    """The response is the project's JSON error with this status and code, naming ``words``."""
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error", "detail"} and body["error"] == code, body
    for word in words:
        assert word in body["detail"], body
    return dict(body)


def files(images: list[tuple[str, bytes]]) -> list[tuple[str, tuple[str, bytes, str]]]:
    """``(name, png)`` pairs as the multipart ``images`` fields of a calibration request."""
    return [("images", (name, data, "image/png")) for name, data in images]


def png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image)
    assert ok
    return buf.tobytes()


def png_header(width: int, height: int) -> bytes:
    """A PNG that declares width x height but holds one tiny IDAT (a decompression bomb's header)."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b"\0" * 64))
        + chunk(b"IEND", b"")
    )


def raw_view() -> np.ndarray:
    """A colour photograph of board pose 0 (three different channels)."""
    gray = boards.board_image(0)
    return cv2.merge([gray, np.roll(gray, 3, axis=1), 255 - gray])
