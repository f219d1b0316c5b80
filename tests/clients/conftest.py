"""A real server with read and write tokens, holding one camera of tests.support.boards
(one for the package: the Python and the C++ client tests share it)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from calib.profiles import Profile
from tests.support import boards
from tests.support.server import Server, serving

READ, WRITE = "line-read-token", "line-write-token"
TOKENS = {"UNDISTORT_READ_TOKENS": READ, "UNDISTORT_WRITE_TOKENS": WRITE}
CAMERA = "line3-cam1"


def add_camera(url: str) -> None:
    """The camera with the true profile of tests.support.boards (640x480)."""
    auth = {"Authorization": f"Bearer {WRITE}"}
    with httpx.Client(base_url=url, headers=auth, timeout=30) as http:
        assert http.post("/cameras", json={"id": CAMERA}).status_code == 201
        profile = Profile(boards.K_TRUE, boards.LENS_TRUE, boards.SIZE).to_json()
        r = http.put(f"/cameras/{CAMERA}/profile", content=profile)
        assert r.status_code in (200, 201), r.text


@pytest.fixture(scope="package")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serving(tmp_path_factory.mktemp("clients"), TOKENS) as s:
        add_camera(s.url)
        yield s


def fetch(url: str, params: dict[str, object], token: str = READ) -> httpx.Response:
    """GET maps directly (not through a client under test)."""
    r = httpx.get(
        f"{url}/cameras/{CAMERA}/maps",
        params=params,  # type: ignore[arg-type]
        headers={"Authorization": f"Bearer {token}"},
        timeout=30,
    )
    assert r.status_code == 200, r.text
    return r


def cache_files(path: Path) -> list[Path]:
    return sorted(p for p in path.iterdir() if p.is_file()) if path.exists() else []
