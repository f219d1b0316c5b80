"""The library snippets of README.md and docs/*.md, run as pasted, and every page's links.

The service sections (``<!-- BEGIN service -->``) need a real server and have
their own test (tests/service/test_docs.py); the snippets here need only the
library. Each page's snippets run in order in one directory of their own, then,
for the pages of COMMAND_PAGES, its ``undistort`` command lines.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calib.targets.pointsfile import parse_points
from tests.support.docs import (
    ROOT,
    all_pages,
    blocks,
    broken_links,
    command_lines,
    library_blocks,
    pages,
)

RUN = [p for p in pages() if library_blocks(p)]


def test_readme_and_docs_have_library_snippets() -> None:
    assert library_blocks(ROOT / "README.md")
    names = {p.name for p in RUN}
    assert {"calibration.md", "maps.md"} <= names, names


#: Pages whose ``undistort`` command lines run after their snippets, in the same directory
#: (the README calibrates the boards its snippet renders; maps.md and planes.md read their
#: camera.json).
COMMAND_PAGES = ("README.md", "maps.md", "planes.md")
#: A comment ending a command line with ": NUMBERS" is the output it documents.
EXPECTED = re.compile(r"#[^:#]*:\s*(-?[\d.]+(?:\s+-?[\d.]+)*)\s*$")


def run_command_lines(page: Path, cwd: Path) -> str:
    """Run the page's command lines with this interpreter's ``undistort``; their stdout."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    out = ""
    for line in command_lines(page):
        run = subprocess.run(
            ["bash", "-euo", "pipefail", "-c", line],
            cwd=cwd, env=env, capture_output=True, text=True, timeout=600,
        )  # fmt: skip
        assert run.returncode == 0, f"{page.name}: {line}\n{run.stderr}"
        expected = EXPECTED.search(line)
        if expected:  # the page quotes what the command prints, digit for digit
            want = expected.group(1).split()
            assert run.stdout.split() == want, f"{page.name}: {line} printed {run.stdout}"
        out += run.stdout
    return out


@pytest.mark.parametrize("page", RUN, ids=[p.name for p in RUN])
def test_page_library_snippets_run(page: Path, tmp_path: Path) -> None:
    """Every snippet runs in order in one directory, then the page's command lines."""
    for i, block in enumerate(library_blocks(page)):
        run = subprocess.run(
            [sys.executable, "-c", block], cwd=tmp_path, capture_output=True, text=True, timeout=300
        )
        assert run.returncode == 0, f"{page.name} python block {i} failed:\n{block}\n{run.stderr}"
    if page.name not in COMMAND_PAGES:
        return
    if page.name == "README.md":
        assert len(list(tmp_path.glob("board*.png"))) >= 3, "the README renders boards to calibrate"
    out = run_command_lines(page, tmp_path)
    if page.name == "README.md":
        assert "auto choice" in out and (tmp_path / "profile.json").is_file()
    if page.name == "maps.md":
        with np.load(tmp_path / "maps.npz") as maps:
            assert maps["map1"].shape == (1080, 1920, 2)
        assert (tmp_path / "corrected.png").stat().st_size > 0
    if page.name == "planes.md":
        with np.load(tmp_path / "metric.npz") as maps:
            assert maps["map1"].shape == (350, 500)
        assert "mm per pixel at the image centre" in out
        assert cv2_shape(tmp_path / "top.png") == (700, 1000)


def cv2_shape(path: Path) -> tuple[int, ...]:
    import cv2

    return tuple(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE).shape)


def test_command_pages_have_command_lines() -> None:
    for name in COMMAND_PAGES:
        page = ROOT / name if name == "README.md" else ROOT / "docs" / name
        assert command_lines(page), name


def test_points_file_examples_parse() -> None:
    """The ``json`` blocks (the points-file formats of docs/calibration.md) are files it reads."""
    found = [(p, b) for p in pages() for b in blocks(p.read_text(), "json")]
    assert [p.name for p, _ in found] == ["calibration.md", "calibration.md"]
    for page, block in found:
        points = parse_points(json.loads(block), f"{page.name} json block")
        assert points.views, page.name


@pytest.mark.parametrize("page", all_pages(), ids=[str(p.relative_to(ROOT)) for p in all_pages()])
def test_page_links_resolve(page: Path) -> None:
    """Every relative link names a file of the repository, and its #anchor a heading there."""
    assert not broken_links(page), f"{page.relative_to(ROOT)}: " + "; ".join(broken_links(page))


def test_link_check_finds_a_missing_file_and_a_missing_heading(tmp_path: Path) -> None:
    (tmp_path / "other.md").write_text("# Other page\n\n## Roles, tokens and limits\n")
    page = tmp_path / "page.md"
    page.write_text(
        "[ok](other.md#roles-tokens-and-limits) [gone](missing.md) [bad](other.md#nothing)\n"
        "[out](../../outside.md) [web](https://example.org) `[code](missing2.md)`\n"
    )
    assert broken_links(page, tmp_path) == [
        "missing.md: no such file",
        "other.md#nothing: no heading #nothing in other.md",
    ]
