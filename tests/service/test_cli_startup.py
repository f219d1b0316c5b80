"""``undistort --help`` parses its arguments before importing any heavy dependency.

Checked in a fresh interpreter (a subprocess): after the top-level help (and after
a mistyped command) none of OpenCV, scipy, numba, FastAPI or SQLAlchemy is in
``sys.modules``; a command's own help imports what that command needs.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("cv2", "scipy", "numba", "fastapi", "sqlalchemy")
PROBE = """
import contextlib, io, json, sys
from service.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
    try:
        main(sys.argv[1:])
    except SystemExit:
        pass
print(json.dumps({"help": out.getvalue(), "modules": sorted(sys.modules)}))
"""


def _probe(*argv: str) -> dict[str, object]:
    done = subprocess.run(
        [sys.executable, "-c", PROBE, *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
        check=True,
    )
    result: dict[str, object] = json.loads(done.stdout.splitlines()[-1])
    return result


@pytest.mark.parametrize("argv", [("--help",), ("no-such-command",)])
def test_top_level_help_imports_nothing_heavy(argv) -> None:
    result = _probe(*argv)
    loaded = set(result["modules"])  # type: ignore[arg-type]
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))
    if argv == ("--help",):
        for command in ("calibrate", "maps", "verify", "serve"):
            assert command in str(result["help"])


def test_a_commands_help_lists_its_options() -> None:
    result = _probe("calibrate", "--help")
    assert "--pattern" in str(result["help"]) and "cv2" in result["modules"]  # type: ignore[operator]


def test_summaries_read_from_source_are_the_run_functions_docstrings() -> None:
    """Reference: the commands as their modules register them when imported."""
    import argparse

    from service.cli import COMMAND_MODULES, commands

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    # add_command gives each parser the run function's whole docstring as its description
    registered = {n: (p.description or "").split("\n", 1)[0] for n, p in sub.choices.items()}
    assert {n: s for n, (_, s) in commands().items()} == registered
