"""The settings table of docs/deployment.md, generated from :class:`service.settings.Settings`.

``python -m tools.settings_doc`` prints the Markdown table (one row per field:
environment variable, type, default, description); ``--write FILE`` replaces the
table between ``<!-- BEGIN settings-table -->`` and ``<!-- END settings-table -->``
in FILE (``make docs``). A test keeps the page equal to this output, so the
descriptions in settings.py are the one place a setting is explained.
"""

from __future__ import annotations

import argparse
import sys
import types
import typing
from pathlib import Path
from typing import Any

from pydantic.fields import FieldInfo

from service.settings import Settings

BEGIN = "<!-- BEGIN settings-table -->"
END = "<!-- END settings-table -->"
#: Defaults computed from the machine at import time, written as the rule rather than
#: as this machine's value (the page must not depend on where it was generated).
RULE_DEFAULTS = {"job_workers": "min(2, CPUs)"}
_UNITS = ((2**30, "GiB"), (2**20, "MiB"), (2**10, "KiB"))


def _type_name(annotation: Any) -> str:
    args = typing.get_args(annotation)
    if isinstance(annotation, types.UnionType) and type(None) in args:
        inner = [a for a in args if a is not type(None)]
        return " or ".join(_type_name(a) for a in inner) + " (optional)"
    if args:
        return str(annotation).replace("typing.", "")
    return str(getattr(annotation, "__name__", annotation))


def _default(name: str, field: FieldInfo) -> str:
    if name in RULE_DEFAULTS:
        return RULE_DEFAULTS[name]
    value = field.get_default(call_default_factory=True)
    if value is None or value == "":
        return "unset"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, float):
        return f"`{value:g}`"
    if isinstance(value, int) and name.endswith("_bytes") and value:
        for size, unit in _UNITS:
            if value % size == 0:
                return f"`{value}` ({value // size} {unit})"
    if isinstance(value, dict):
        return f"`{value}`" if value else "`{}`"
    return f"`{value}`"


def settings_table() -> str:
    """The Markdown table of every ``UNDISTORT_*`` setting, in the class's order."""
    prefix = str(Settings.model_config.get("env_prefix", ""))
    rows = ["| variable | type | default | meaning |", "| --- | --- | --- | --- |"]
    for name, field in Settings.model_fields.items():
        description = (field.description or "").replace("|", "\\|").replace("\n", " ")
        rows.append(
            f"| `{prefix}{name.upper()}` | {_type_name(field.annotation)} "
            f"| {_default(name, field)} | {description} |"
        )
    return "\n".join(rows) + "\n"


def rewrite(path: Path) -> bool:
    """Replace the table between the markers in ``path``; True when the file changed.

    Raises:
        ValueError: ``path`` has no pair of markers.
    """
    text = path.read_text()
    if BEGIN not in text or END not in text:
        raise ValueError(f"{path} has no {BEGIN} ... {END} markers")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    new = f"{head}{BEGIN}\n{settings_table()}{END}{tail}"
    if new != text:
        path.write_text(new)
    return new != text


def documented_table(path: Path) -> str:
    """The table as it stands between the markers of ``path``."""
    text = path.read_text()
    return text.split(BEGIN, 1)[1].split(END, 1)[0].lstrip("\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.settings_doc", description=__doc__)
    parser.add_argument("--write", type=Path, metavar="FILE", help="rewrite the table in FILE")
    args = parser.parse_args(argv)
    if args.write is None:
        sys.stdout.write(settings_table())
    elif rewrite(args.write):
        sys.stdout.write(f"{args.write}: settings table rewritten\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
