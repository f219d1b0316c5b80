"""service.client's disk cache and outage fallback against a real server behind a proxy that
refuses, cuts answers mid-body or answers 503."""

from __future__ import annotations

import io
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from service.client import (
    ServiceUnreachableError,
    StaleMapsWarning,
    UndistortClient,
    UndistortError,
)
from tests.clients.conftest import CAMERA, READ, cache_files, fetch
from tests.support.cutproxy import CutProxy, cut_proxy
from tests.support.server import Server

SIZE = (320, 240)


@pytest.fixture
def proxy(server: Server) -> Iterator[CutProxy]:
    with cut_proxy(server.url) as p:
        yield p


def client(url: str, cache: Path, **kw: object) -> UndistortClient:
    return UndistortClient(url, token=READ, cache_dir=cache, timeout=10, **kw)  # type: ignore[arg-type]


def want(url: str) -> dict[str, np.ndarray]:
    """The .npz of the same request, fetched directly."""
    r = fetch(url, {"width": SIZE[0], "height": SIZE[1], "alpha": 0.0, "map_type": "fixed16"})
    with np.load(io.BytesIO(r.content)) as z:
        return {k: z[k] for k in z.files}


def test_one_file_per_entry_revalidated_and_equal_to_the_npz(
    server: Server, tmp_path: Path
) -> None:
    with client(server.url, tmp_path) as c:
        map1, map2, P, _ = c.maps(CAMERA, *SIZE)
        assert c.maps_source == "server" and c.downloads == 1
    ref = want(server.url)
    np.testing.assert_array_equal(map1, ref["map1"])
    np.testing.assert_array_equal(map2, ref["map2"])
    np.testing.assert_array_equal(P, ref["camera_matrix"])
    files = cache_files(tmp_path)
    assert [p.suffix for p in files] == [".umaps"]  # tables and ETag in one file, no temporary left
    with client(server.url, tmp_path) as restarted:
        restarted.maps(CAMERA, *SIZE)
        assert restarted.maps_source == "revalidated" and restarted.downloads == 0


@pytest.mark.parametrize("mode", ["refuse", "cut", "error"])
def test_outage_serves_the_cached_maps_with_a_warning(
    proxy: CutProxy, server: Server, tmp_path: Path, mode: str
) -> None:
    with client(proxy.url, tmp_path) as c:
        first = c.maps(CAMERA, *SIZE)
    proxy.set_mode(mode, cut_after=60)  # the 304 is short: cut inside its headers
    with (
        client(proxy.url, tmp_path) as c,
        pytest.warns(StaleMapsWarning, match="profile version 1") as w,
    ):
        again = c.maps(CAMERA, *SIZE)
    assert c.maps_source == "offline" and "ETag" in str(w[0].message)
    np.testing.assert_array_equal(again[0], first[0])
    # the fallback turned off: the outage is raised
    with (
        client(proxy.url, tmp_path, offline_fallback=False) as c,
        pytest.raises(UndistortError) as err,
    ):
        c.maps(CAMERA, *SIZE)
    assert err.value.status in (0, 503)


@pytest.mark.parametrize("mode", ["refuse", "cut"])
def test_outage_with_a_cold_cache_fails_clearly(proxy: CutProxy, tmp_path: Path, mode: str) -> None:
    proxy.set_mode(mode, cut_after=60)  # the 304 is short: cut inside its headers
    with (
        client(proxy.url, tmp_path) as c,
        pytest.raises(ServiceUnreachableError, match="no cached maps"),
    ):
        c.maps(CAMERA, *SIZE)
    assert cache_files(tmp_path) == []  # a cut download left nothing behind


def test_a_cut_download_keeps_the_previous_complete_entry(
    proxy: CutProxy, server: Server, tmp_path: Path
) -> None:
    with client(proxy.url, tmp_path) as c:
        c.maps(CAMERA, *SIZE)
        c.maps(CAMERA, *SIZE, alpha=1.0)
    entry = max(cache_files(tmp_path), key=lambda p: p.stat().st_mtime_ns)
    before = entry.read_bytes()
    entry.unlink()  # the alpha=1 entry must be downloaded again, and that download is cut
    proxy.set_mode("cut", cut_after=50000)
    with client(proxy.url, tmp_path) as c, pytest.raises(ServiceUnreachableError):
        c.maps(CAMERA, *SIZE, alpha=1.0)
    assert not entry.exists() and len(cache_files(tmp_path)) == 1
    proxy.set_mode("pass")
    with client(proxy.url, tmp_path) as c:
        c.maps(CAMERA, *SIZE, alpha=1.0)
        assert c.maps_source == "server"
    assert entry.read_bytes() == before


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_a_damaged_entry_is_ignored_never_used(
    proxy: CutProxy, tmp_path: Path, damage: str
) -> None:
    with client(proxy.url, tmp_path) as c:
        c.maps(CAMERA, *SIZE)
    (entry,) = cache_files(tmp_path)
    data = bytearray(entry.read_bytes())
    if damage == "truncate":
        del data[len(data) // 2 :]
    else:
        data[len(data) // 2] ^= 0x10
    entry.write_bytes(bytes(data))
    # the server up: downloaded again (not revalidated against the damaged copy's ETag)
    with client(proxy.url, tmp_path) as c, pytest.warns(UserWarning, match="damaged cache entry"):
        c.maps(CAMERA, *SIZE)
        assert c.maps_source == "server" and c.downloads == 1
    entry.write_bytes(bytes(data))
    # the server down: no verified copy, a clear failure rather than the damaged tables
    proxy.set_mode("refuse")
    with (
        client(proxy.url, tmp_path) as c,
        pytest.raises(ServiceUnreachableError, match="no cached"),
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore", UserWarning)
        c.maps(CAMERA, *SIZE)


@pytest.mark.parametrize(("token", "status"), [("wrong-token", 403), (None, 401)])
def test_refused_requests_are_never_answered_from_the_cache(
    server: Server, tmp_path: Path, token: str | None, status: int
) -> None:
    with client(server.url, tmp_path) as c:
        c.maps(CAMERA, *SIZE)
    with (
        UndistortClient(server.url, token=token, cache_dir=tmp_path) as c,
        pytest.raises(UndistortError) as err,
    ):
        c.maps(CAMERA, *SIZE)
    assert err.value.status == status
    with client(server.url, tmp_path) as c, pytest.raises(UndistortError) as err:
        c.maps("no-such-camera", *SIZE)
    assert err.value.status == 404
