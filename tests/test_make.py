"""The Makefile's install recipes, read through ``make -n`` (what it would run, nothing run)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _dry_run(target: str, venv: Path) -> str:
    make = shutil.which("make")
    if make is None:
        pytest.fail("make is not installed (apt-get install make)")
    # run as a make of its own: under `make test` the inherited MAKELEVEL/MAKEFLAGS would add
    # "make[1]: Entering directory" lines and the parent's options
    env = {k: v for k, v in os.environ.items() if k not in ("MAKELEVEL", "MAKEFLAGS", "MFLAGS")}
    run = subprocess.run(
        [make, "--no-print-directory", "-n", target, f"VENV={venv}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert run.returncode == 0, run.stderr
    return run.stdout


def test_make_serve_installs_the_service_not_the_development_tools(tmp_path: Path) -> None:
    """A fresh `make serve` installs the service's extras, pinned by the lock file, and none of
    the test, lint and browser tools of `.[dev]`."""
    commands = _dry_run("serve", tmp_path / "venv")
    installs = [line for line in commands.splitlines() if "pip install" in line and " -e " in line]
    assert len(installs) == 1, commands
    assert "'.[service,postgres]'" in installs[0] and "-c requirements.lock" in installs[0]
    assert "[dev]" not in commands
    assert (
        commands.rstrip().splitlines()[-1].endswith("undistort serve --host 127.0.0.1 --port 8000")
    )


def test_make_serve_after_make_install_installs_nothing(tmp_path: Path) -> None:
    """The development venv holds the service: once it is installed, serve just runs."""
    venv = tmp_path / "venv"
    venv.mkdir()
    for stamp in (".installed", ".installed-service"):
        (venv / stamp).touch()  # newer than pyproject.toml and requirements.lock
    commands = _dry_run("serve", venv)
    assert "pip install" not in commands and "undistort serve" in commands
