"""The README's library snippets (outside the service section), run as pasted.

The service walk-through has its own test against a real server
(tests/service/test_readme.py); these are the ones that need only the library.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def library_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text()
    service = text[text.index("<!-- BEGIN service -->") : text.index("<!-- END service -->")]
    text = text.replace(service, "")
    return [str(b) for b in re.findall(r"```python\n(.*?)```", text, flags=re.S)]


def test_readme_has_library_snippets() -> None:
    assert len(library_blocks()) >= 2


def test_readme_library_snippets_run_and_calibrate_from_rendered_boards(tmp_path: Path) -> None:
    """Every snippet runs in order in one directory; the rendered boards then calibrate."""
    for i, block in enumerate(library_blocks()):
        run = subprocess.run(
            [sys.executable, "-c", block], cwd=tmp_path, capture_output=True, text=True, timeout=300
        )
        assert run.returncode == 0, f"README python block {i} failed:\n{block}\n{run.stderr}"
    boards = sorted(str(p.name) for p in tmp_path.glob("board*.png"))
    assert len(boards) >= 3
    run = subprocess.run(
        [sys.executable, "-m", "service.cli", "calibrate", *boards, "--pattern", "9x6",
         "--square", "25", "--model", "all", "--out", "profile.json"],
        cwd=tmp_path, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "auto choice" in run.stdout and (tmp_path / "profile.json").is_file()
