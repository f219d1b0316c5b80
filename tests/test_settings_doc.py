"""The settings table of docs/deployment.md is the one tools.settings_doc generates."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from service.settings import Settings
from tests.support.service import ROOT
from tools.settings_doc import BEGIN, END, documented_table, rewrite, settings_table

PAGE = ROOT / "docs" / "deployment.md"


def test_deployment_page_table_equals_the_generated_one() -> None:
    assert documented_table(PAGE) == settings_table(), "run `make docs` to regenerate it"


def test_every_setting_has_a_row_and_a_description() -> None:
    table = settings_table()
    for name, field in Settings.model_fields.items():
        assert field.description, f"{name} has no description="
        assert f"| `UNDISTORT_{name.upper()}` |" in table


def test_machine_dependent_default_is_written_as_its_rule() -> None:
    row = next(r for r in settings_table().splitlines() if "UNDISTORT_JOB_WORKERS" in r)
    assert "min(2, CPUs)" in row


def test_rewrite_replaces_a_stale_table_and_keeps_the_rest(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text(f"before\n{BEGIN}\n| old |\n{END}\nafter\n")
    assert rewrite(page) is True
    assert page.read_text() == f"before\n{BEGIN}\n{settings_table()}{END}\nafter\n"
    assert rewrite(page) is False  # already current: the file is left alone


def test_rewrite_refuses_a_page_without_markers(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text("no table here\n")
    with pytest.raises(ValueError, match="markers"):
        rewrite(page)


def test_module_prints_the_table() -> None:
    run = subprocess.run(
        [sys.executable, "-m", "tools.settings_doc"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout == settings_table()
