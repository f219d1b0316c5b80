"""The service sections of README.md and docs/*.md, run as pasted against a real server.

A page's ``<!-- BEGIN service -->`` ... ``<!-- END service -->`` sections hold
what needs a running service: the curl walk-through of docs/service.md (``sh``)
and the README's Python client example (``python``). Every ``sh`` block runs
first, in page order, then every ``python`` block, on one server.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.support.docs import service_blocks
from tests.support.server import start_server
from tests.support.service import ROOT


def test_service_sections_hold_the_walkthrough_and_the_client_example() -> None:
    assert [p.name for p, _ in service_blocks("sh")] == ["service.md"]
    assert [p.name for p, _ in service_blocks("python")] == ["README.md"]


@pytest.fixture
def workdir(tmp_path: Path, shared_data: Path) -> Path:
    """A directory laid out like the clone: .venv here, the shared data at ../shared."""
    repo = tmp_path / "repo"
    repo.mkdir()
    (repo / ".venv").symlink_to(ROOT / ".venv")
    (tmp_path / "shared").symlink_to(shared_data.parent)
    return repo


@pytest.mark.realdata
def test_service_walkthrough_and_client_example(tmp_path: Path, workdir: Path) -> None:
    server = start_server(tmp_path / "server", {"UNDISTORT_JOB_WORKERS": "1"})
    files = tmp_path / "out"
    files.mkdir()
    try:
        out = ""
        for page, block in service_blocks("sh"):
            run = subprocess.run(
                ["bash", "-euo", "pipefail", "-c", block],
                cwd=workdir,
                env={"URL": server.url, "PATH": "/usr/bin:/bin", "OUT": str(files)},
                capture_output=True,
                text=True,
                timeout=600,
            )
            assert run.returncode == 0, f"{page.name}:\n{run.stdout}{run.stderr}"
            out += run.stdout
        assert "succeeded 13 / 13" in out and "\n304\n" in out
        # each step's output on lines of its own: the camera of step 1 is one JSON line
        assert any(
            line.startswith("{") and json.loads(line).get("id") == "line3-cam1"
            for line in out.splitlines()
        ), out[:500]
        assert "corrected (480, 640, 3)" in out
        with np.load(files / "maps.npz") as maps:
            assert maps["map1"].shape == (480, 640, 2)
        assert (files / "left01-served.jpg").stat().st_size > 0
        assert (files / "left01-corrected.png").stat().st_size > 0
        # nothing written where it was pasted (the repository root)
        assert sorted(p.name for p in workdir.iterdir()) == [".venv"]
        for page, block in service_blocks("python"):
            snippet = block.replace("http://127.0.0.1:8000", server.url)
            run = subprocess.run(
                [sys.executable, "-c", snippet],
                cwd=workdir,
                env={**os.environ, "TMPDIR": str(tmp_path)},
                capture_output=True,
                text=True,
                timeout=600,
            )
            assert run.returncode == 0, f"{page.name}:\n{run.stdout}{run.stderr}"
            assert "profile version 1" in run.stdout
        assert sorted(p.name for p in workdir.iterdir()) == [".venv"]
    finally:
        server.stop()
