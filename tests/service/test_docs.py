"""The README's service walk-through and Python snippet, run as pasted against a real server."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.support.server import start_server
from tests.support.service import ROOT

README = ROOT / "README.md"


def section() -> str:
    text = README.read_text()
    return text[text.index("<!-- BEGIN service -->") : text.index("<!-- END service -->")]


def block(language: str) -> str:
    found = re.findall(rf"```{language}\n(.*?)```", section(), flags=re.S)
    assert len(found) == 1, f"expected one {language} block in the README's service section"
    return str(found[0])


@pytest.fixture
def workdir(tmp_path: Path, shared_data: Path) -> Path:
    """A directory laid out like the clone: .venv here, the shared data at ../shared."""
    repo = tmp_path / "repo"
    repo.mkdir()
    (repo / ".venv").symlink_to(ROOT / ".venv")
    (tmp_path / "shared").symlink_to(shared_data.parent)
    return repo


@pytest.mark.realdata
def test_readme_walkthrough_and_client_snippet(tmp_path: Path, workdir: Path) -> None:
    server = start_server(tmp_path / "server", {"UNDISTORT_JOB_WORKERS": "1"})
    files = tmp_path / "out"
    files.mkdir()
    try:
        run = subprocess.run(
            ["bash", "-euo", "pipefail", "-c", block("sh")],
            cwd=workdir,
            env={"URL": server.url, "PATH": "/usr/bin:/bin", "OUT": str(files)},
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert run.returncode == 0, run.stdout + run.stderr
        out = run.stdout
        assert "succeeded 13 / 13" in out and "\n304\n" in out
        assert "corrected (480, 640, 3)" in out
        with np.load(files / "maps.npz") as maps:
            assert maps["map1"].shape == (480, 640, 2)
        assert (files / "left01-served.jpg").stat().st_size > 0
        assert (files / "left01-corrected.png").stat().st_size > 0
        # nothing written where it was pasted (the repository root)
        assert sorted(p.name for p in workdir.iterdir()) == [".venv"]
        snippet = block("python").replace("http://127.0.0.1:8000", server.url)
        run = subprocess.run(
            [sys.executable, "-c", snippet],
            cwd=workdir,
            env={**os.environ, "TMPDIR": str(tmp_path)},
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert run.returncode == 0, run.stdout + run.stderr
        assert "profile version 2" in run.stdout
        assert sorted(p.name for p in workdir.iterdir()) == [".venv"]
    finally:
        server.stop()
