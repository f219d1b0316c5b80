"""The project's Markdown pages and the code blocks their tests run.

The pages are README.md and docs/*.md (docs/history/ is a record, not run).
A page's ``<!-- BEGIN service -->`` ... ``<!-- END service -->`` sections need a
running server (tests/service/test_docs.py); every other fenced ``python``
block needs only the library (tests/test_docs.py).
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SERVICE_BEGIN, SERVICE_END = "<!-- BEGIN service -->", "<!-- END service -->"


def pages() -> list[Path]:
    """README.md, then docs/*.md in name order."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def all_pages() -> list[Path]:
    """Every Markdown page of the project, docs/history/ included (for the link check)."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def split_service(text: str) -> tuple[str, str]:
    """(the page without its service sections, the service sections joined in order)."""
    outside, inside = [], []
    rest = text
    while SERVICE_BEGIN in rest:
        head, tail = rest.split(SERVICE_BEGIN, 1)
        if SERVICE_END not in tail:
            raise AssertionError(f"{SERVICE_BEGIN} without {SERVICE_END}")
        section, rest = tail.split(SERVICE_END, 1)
        outside.append(head)
        inside.append(section)
    outside.append(rest)
    return "".join(outside), "".join(inside)


def blocks(text: str, language: str) -> list[str]:
    """The fenced code blocks of ``language`` in ``text``, in order."""
    return [str(b) for b in re.findall(rf"^```{language}\n(.*?)^```", text, flags=re.S | re.M)]


def library_blocks(page: Path) -> list[str]:
    """The page's python blocks outside its service sections."""
    return blocks(split_service(page.read_text())[0], "python")


def service_blocks(language: str) -> list[tuple[Path, str]]:
    """(page, block) of every ``language`` block in the service sections of every page."""
    found = []
    for page in pages():
        for block in blocks(split_service(page.read_text())[1], language):
            found.append((page, block))
    return found


def command_lines(page: Path) -> list[str]:
    """The page's indented shell lines that run the ``undistort`` command, in order."""
    text = re.sub(r"^```.*?^```", "", page.read_text(), flags=re.S | re.M)
    return re.findall(r"^    ((?:undistort |echo [^|]*\| undistort ).*)$", text, flags=re.M)


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces to '-'."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """The anchors of the page's headings (outside code blocks)."""
    text = re.sub(r"^```.*?^```", "", page.read_text(), flags=re.S | re.M)
    return {slug(h) for h in re.findall(r"^#{1,6} (.+)$", text, flags=re.M)}


def links(page: Path) -> list[str]:
    """The targets of the page's inline Markdown links (outside code blocks and code spans)."""
    text = re.sub(r"^```.*?^```", "", page.read_text(), flags=re.S | re.M)
    text = re.sub(r"`[^`\n]*`", "", text)
    return re.findall(r"\]\(([^)\s]+)\)", text)


def broken_links(page: Path, root: Path = ROOT) -> list[str]:
    """The page's relative links whose file, or whose #anchor in a Markdown file, is missing.

    Links that leave ``root`` (``../shared/...``: the shared data and the seed's
    mathematics beside the clone) and absolute URLs are not checked.
    """
    broken = []
    for target in links(page):
        if "://" in target or target.startswith("mailto:"):
            continue
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        if not file.is_relative_to(root):
            continue
        if not file.exists():
            broken.append(f"{target}: no such file")
        elif anchor and file.suffix == ".md" and anchor not in anchors(file):
            broken.append(f"{target}: no heading #{anchor} in {file.name}")
    return broken
