"""clients/cpp built with CMake (once per session), installed, and its examples built against
the installed package, then run against a real server (through a proxy that can fail).

The reference images are cv2.remap of the .npz maps in Debian's python3-opencv, the
OpenCV library the C++ client links (tools/ensure-cpp.sh installs both): OpenCV 5 (the
venv's cv2) rounds bilinear float maps differently from Debian's 4.6.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest

from tests.clients.conftest import CAMERA, READ, cache_files, fetch
from tests.support import boards
from tests.support.cutproxy import CutProxy, cut_proxy
from tests.support.docs import service_blocks
from tests.support.server import ROOT, Server

SOURCE = ROOT / "clients" / "cpp"
BUILD = ROOT / "build" / "cpp-client"
SYSTEM_PYTHON = "/usr/bin/python3"
REFERENCE = """
import sys, cv2, numpy as np
maps = np.load(sys.argv[1])
raw = cv2.imread(sys.argv[2], cv2.IMREAD_UNCHANGED)
out = cv2.remap(raw, maps["map1"], maps["map2"], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
cv2.imwrite(sys.argv[3], out)
print(cv2.__version__)
"""


@dataclass(frozen=True)
class Built:
    remap: Path
    points: Path
    prefix: Path


def run(cmd: list[str], **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, **kw)  # type: ignore[call-overload,no-any-return]


@pytest.fixture(scope="session")
def built() -> Built:
    """Configure, build and install the library, then build the examples as a consumer of the
    installed package (find_package(UndistortClient)): the install is what they link."""
    missing = [t for t in ("cmake", "g++", "pkg-config") if shutil.which(t) is None]
    if missing or run(["pkg-config", "--exists", "opencv4", "libcurl"]).returncode != 0:
        pytest.fail(
            f"the C++ toolchain is missing ({missing or 'OpenCV/libcurl'}): run tools/ensure-cpp.sh"
        )
    lib, prefix, examples = BUILD / "lib", BUILD / "install", BUILD / "examples"
    steps = [
        ["cmake", "-S", str(SOURCE), "-B", str(lib), "-DCMAKE_BUILD_TYPE=Release",
         "-DUNDISTORT_BUILD_EXAMPLES=OFF", "-DCMAKE_CXX_FLAGS=-Wall -Wextra -Werror"],
        ["cmake", "--build", str(lib), "-j2"],
        ["cmake", "--install", str(lib), "--prefix", str(prefix)],
        ["cmake", "-S", str(SOURCE / "examples"), "-B", str(examples), "-DCMAKE_BUILD_TYPE=Release",
         f"-DCMAKE_PREFIX_PATH={prefix}", "-DCMAKE_CXX_FLAGS=-Wall -Wextra -Werror"],
        ["cmake", "--build", str(examples), "-j2"],
    ]  # fmt: skip
    for step in steps:
        done = run(step)
        assert done.returncode == 0, f"{' '.join(step)}\n{done.stdout}{done.stderr}"
    assert (prefix / "include" / "undistort" / "client.hpp").is_file()
    assert (prefix / "lib" / "cmake" / "UndistortClient" / "UndistortClientConfig.cmake").is_file()
    return Built(examples / "undistort_remap", examples / "undistort_points", prefix)


@pytest.fixture
def proxy(server: Server) -> Iterator[CutProxy]:
    with cut_proxy(server.url) as p:
        yield p


def image(path: Path, size: tuple[int, int]) -> Path:
    """A colour board photograph at ``size`` (three different channels)."""
    gray = cv2.resize(boards.board_image(0), size, interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(path), cv2.merge([gray, np.roll(gray, 3, axis=1), 255 - gray]))
    return path


def remap(
    built: Built, url: str, out: Path, cache: Path | None, *args: str, token: str = READ
) -> subprocess.CompletedProcess[str]:
    cmd = [
        str(built.remap),
        url,
        CAMERA,
        str(out.parent / "in.png"),
        str(out),
        "--token",
        token,
        *args,
    ]
    if cache is not None:
        cmd += ["--cache-dir", str(cache)]
    return run(cmd)


#: Both map types, two sizes, three alphas (none: the profile's camera matrix); small images.
CASES = [
    ("float32", (160, 120), None),
    ("fixed16", (160, 120), "0"),
    ("float32", (320, 240), "1"),
]


@pytest.mark.parametrize(("map_type", "size", "alpha"), CASES)
def test_output_is_cv2_remap_of_the_npz_maps_and_a_second_run_revalidates(
    built: Built,
    server: Server,
    tmp_path: Path,
    map_type: str,
    size: tuple[int, int],
    alpha: str | None,
) -> None:
    raw = image(tmp_path / "in.png", size)
    out, cache = tmp_path / "out.png", tmp_path / "cache"
    args = ["--map-type", map_type, *(["--alpha", alpha] if alpha else [])]
    first = remap(built, server.url, out, cache, *args)
    assert first.returncode == 0, first.stderr
    assert "maps: downloaded from the server (profile version 1" in first.stderr
    params: dict[str, object] = {"width": size[0], "height": size[1], "map_type": map_type}
    if alpha:
        params["alpha"] = alpha
    (tmp_path / "maps.npz").write_bytes(fetch(server.url, params).content)
    ref = run(
        [
            SYSTEM_PYTHON,
            "-c",
            REFERENCE,
            str(tmp_path / "maps.npz"),
            str(raw),
            str(tmp_path / "ref.png"),
        ]
    )
    assert ref.returncode == 0, ref.stderr
    assert ref.stdout.strip() == run(["pkg-config", "--modversion", "opencv4"]).stdout.strip()
    got, want = (
        cv2.imread(str(out), cv2.IMREAD_UNCHANGED),
        cv2.imread(str(tmp_path / "ref.png"), cv2.IMREAD_UNCHANGED),
    )
    assert got.shape == (size[1], size[0], 3)
    np.testing.assert_array_equal(got, want)
    (entry,) = cache_files(cache)
    stat = entry.stat()
    second = remap(built, server.url, tmp_path / "again.png", cache, *args)
    assert second.returncode == 0, second.stderr
    assert "from the cache, revalidated by the server (304 Not Modified)" in second.stderr
    assert entry.stat().st_mtime_ns == stat.st_mtime_ns and entry.stat().st_ino == stat.st_ino
    assert (tmp_path / "again.png").read_bytes() == out.read_bytes()


def test_server_down_warm_cache_serves_and_says_so_cold_cache_fails(
    built: Built, proxy: CutProxy, tmp_path: Path
) -> None:
    """The service's port closed (what a stopped server looks like: connection refused)."""
    image(tmp_path / "in.png", (160, 120))
    out, cache = tmp_path / "out.png", tmp_path / "cache"
    assert remap(built, proxy.url, out, cache).returncode == 0
    proxy.set_mode("refuse")
    warm = remap(built, proxy.url, tmp_path / "offline.png", cache)
    assert warm.returncode == 0, warm.stderr
    assert "from the cache, the server is unreachable" in warm.stderr
    assert "using the cached maps of profile version 1" in warm.stderr
    assert "Couldn't connect" in warm.stderr
    assert (tmp_path / "offline.png").read_bytes() == out.read_bytes()
    cold = remap(built, proxy.url, out, tmp_path / "cold")
    assert cold.returncode == 1 and "unreachable" in cold.stderr and "no cached maps" in cold.stderr
    off = remap(built, proxy.url, out, cache, "--no-offline")
    assert off.returncode == 1 and "the offline fallback is off" in off.stderr


def test_a_wrong_token_is_a_clear_error_never_the_cache(
    built: Built, server: Server, tmp_path: Path
) -> None:
    image(tmp_path / "in.png", (160, 120))
    cache = tmp_path / "cache"
    assert remap(built, server.url, tmp_path / "out.png", cache).returncode == 0
    for token, status in (("wrong-token", "403 forbidden"), ("", "401 unauthorized")):
        bad = remap(built, server.url, tmp_path / "bad.png", cache, token=token)
        assert bad.returncode == 1 and f"error: {status}:" in bad.stderr, bad.stderr
        assert not (tmp_path / "bad.png").exists()


@pytest.mark.parametrize("damage", ["truncate", "flip", "cut"])
def test_damaged_entries_and_cut_downloads(
    built: Built, proxy: CutProxy, tmp_path: Path, damage: str
) -> None:
    """A truncated or flipped entry is ignored and downloaded again; a download cut mid-body
    serves the complete entry kept before it (or, cold, fails clearly)."""
    image(tmp_path / "in.png", (320, 240))
    out, cache = tmp_path / "out.png", tmp_path / "cache"
    assert remap(built, proxy.url, out, cache).returncode == 0
    (entry,) = cache_files(cache)
    good = entry.read_bytes()
    if damage == "cut":
        entry.unlink()
        proxy.set_mode("cut", cut_after=40000)
        cut = remap(built, proxy.url, tmp_path / "cut.png", cache)
        assert (
            cut.returncode == 1 and "unreachable" in cut.stderr and "no cached maps" in cut.stderr
        )
        assert cache_files(cache) == []  # nothing half-written kept
        entry.write_bytes(good)
        # warm: an answer cut in its status line (libcurl takes a 304 whose status line
        # arrived as an answer), then a 503, are both served from the cache
        for mode, reason in (("cut", "Server returned nothing"), ("error", "503 unavailable")):
            proxy.set_mode(mode, cut_after=10)
            warm = remap(built, proxy.url, tmp_path / "warm.png", cache)
            assert warm.returncode == 0 and "the server is unreachable" in warm.stderr, warm.stderr
            assert reason in warm.stderr, warm.stderr
            assert (tmp_path / "warm.png").read_bytes() == out.read_bytes()
        return
    data = bytearray(good)
    if damage == "truncate":
        del data[len(data) // 3 :]
    else:
        data[len(data) // 2] ^= 0x04
    entry.write_bytes(bytes(data))
    proxy.set_mode("refuse")
    down = remap(built, proxy.url, tmp_path / "down.png", cache)
    assert down.returncode == 1 and "ignoring the damaged cache entry" in down.stderr, down.stderr
    proxy.set_mode("pass")
    again = remap(built, proxy.url, tmp_path / "again.png", cache)
    assert again.returncode == 0 and "downloaded from the server" in again.stderr, again.stderr
    assert entry.read_bytes() == good and (tmp_path / "again.png").read_bytes() == out.read_bytes()


def test_points_over_http_match_the_service(built: Built, server: Server) -> None:
    pts = "12.5 30\n320 240\n630 470\n"
    und = run([str(built.points), server.url, CAMERA, "--token", READ, "--alpha", "0"], input=pts)
    assert und.returncode == 0, und.stderr
    auth = {"Authorization": f"Bearer {READ}"}
    body = {"points": [[12.5, 30.0], [320.0, 240.0], [630.0, 470.0]]}
    want = httpx.post(
        f"{server.url}/cameras/{CAMERA}/undistort-points",
        params={"alpha": 0},
        json=body,
        headers=auth,
    ).json()
    got = [[float(v) for v in line.split()] for line in und.stdout.splitlines()]
    assert got == want["points"]  # %.17g round-trips the doubles exactly
    back = run(
        [str(built.points), server.url, CAMERA, "--token", READ, "--alpha", "0", "--distort"],
        input=und.stdout,
    )
    assert back.returncode == 0, back.stderr
    np.testing.assert_allclose(
        [[float(v) for v in line.split()] for line in back.stdout.splitlines()],
        body["points"],
        atol=1e-6,
    )
    missing = run([str(built.points), server.url, "no-such-camera", "--token", READ], input=pts)
    assert missing.returncode == 1 and "error: 404 not_found:" in missing.stderr


def test_the_readme_example_builds_against_the_install_and_runs(
    built: Built, server: Server, tmp_path: Path
) -> None:
    """The README's C++ block, compiled as pasted against the installed package, with this
    server, its read token and a cache of this test in place of the line's."""
    ((page, block),) = service_blocks("cpp")
    assert page.name == "README.md"
    image(tmp_path / "left02.jpg", boards.SIZE)
    source = (
        block.replace("http://127.0.0.1:8000", server.url)
        .replace('"", "/var/cache/undistort"', f'"{READ}", "{tmp_path / "cache"}"')
        .replace('"demo-left"', f'"{CAMERA}"')
        .replace("../shared/data/opencv-left/left02.jpg", str(tmp_path / "left02.jpg"))
    )
    (tmp_path / "example.cpp").write_text(source)
    flags = run(["pkg-config", "--cflags", "--libs", "opencv4", "libcurl"]).stdout.split()
    lib = built.prefix / "lib"
    cc = run(
        ["g++", "-std=c++17", "-O0", str(tmp_path / "example.cpp"), f"-I{built.prefix / 'include'}",
         f"-L{lib}", "-lundistort_client", *flags, "-o", str(tmp_path / "example")]
    )  # fmt: skip
    assert cc.returncode == 0, cc.stderr
    for source_word in ("server", "revalidated"):
        done = run([str(tmp_path / "example")])
        assert done.returncode == 0, done.stderr
        assert done.stdout == f"maps from the {source_word}, profile version 1\n"
