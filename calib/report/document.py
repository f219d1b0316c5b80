"""The report as data: its figures (PNG bytes), tables (cells), summary and warnings.

Readers of a report (the HTML page, the service, the tests) import these types
only; :mod:`calib.report.figures` and :mod:`calib.report.text` make them and
:mod:`calib.report.html` renders them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

from calib.calibration.verdict import Verdict


@dataclass(frozen=True)
class Cell:
    r"""One table cell: its text (``\n`` breaks a line) and an optional colour swatch before it."""

    text: str
    swatch: str | None = None


@dataclass(frozen=True)
class Row:
    """One table row; ``kind`` is ``""``, ``"winner"`` or ``"failed"`` (its last cell spans the rest)."""

    cells: tuple[Cell, ...]
    kind: str = ""


@dataclass(frozen=True)
class Table:
    """A table of the report: title, column heads, rows and a note under it."""

    title: str
    head: tuple[str, ...]
    rows: tuple[Row, ...]
    note: str = ""
    css_class: str = ""

    def column(self, head: str) -> list[str]:
        """The texts of the column called ``head`` (rows that span it give "")."""
        k = self.head.index(head)
        return [r.cells[k].text if k < len(r.cells) else "" for r in self.rows]


@dataclass(frozen=True)
class Figure:
    """One picture of the report: a key, a title, a caption and the PNG bytes."""

    key: str
    title: str
    caption: str
    png: bytes


@dataclass(frozen=True)
class Report:
    """A calibration report: its figures, its tables and what could not be drawn.

    Attributes:
        title: the page title.
        summary: ``(label, value)`` rows of the headline figures.
        figures: the pictures, in report order.
        tables: the tables (model selection, standard deviations), as data.
        warnings: what an engineer must look at before trusting the profile.
        missing: ``(what, why)`` for every figure that was left out.
        verdict: the quality gate's verdict on the profile's fit (status and
            reasons), shown first; None when the profile carries none.
    """

    title: str
    summary: tuple[tuple[str, str], ...]
    figures: tuple[Figure, ...]
    tables: tuple[Table, ...]
    warnings: tuple[str, ...] = ()
    missing: tuple[tuple[str, str], ...] = ()
    verdict: Verdict | None = None

    def figure(self, key: str) -> Figure:
        """The figure called ``key``.

        Raises:
            KeyError: no such figure in this report.
        """
        return _named(self.figures, "key", key)

    def table(self, title: str) -> Table:
        """The table called ``title``.

        Raises:
            KeyError: no such table in this report.
        """
        return _named(self.tables, "title", title)

    def html(self) -> str:
        """The report as one self-contained HTML page (no external assets)."""
        from calib.report.html import render

        return render(self)


_Item = TypeVar("_Item", "Figure", "Table")


def _named(items: tuple[_Item, ...], attr: str, name: str) -> _Item:
    """The item of ``items`` whose ``attr`` is ``name``; KeyError naming it when there is none."""
    for item in items:
        if getattr(item, attr) == name:
            return item
    raise KeyError(name)
