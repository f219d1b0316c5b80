"""The report as one self-contained HTML page: ``templates/report.html`` through Jinja2.

Every value reaches the page through the template, autoescaped; the figures are
inline ``data:`` PNGs, the style inline, no script and no external asset.
Jinja2 is imported only when a page is rendered.
"""

from __future__ import annotations

import base64
from functools import cache
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import jinja2

    from calib.report.document import Report


#: The figures shown after the tables (item 5), in report order, and the planes' after them.
AFTER_TABLES = ("image", "uncertainty", "diff")
#: The keys of the measuring planes' figures start so (``plane-NAME``).
PLANE_KEY = "plane-"


def _after_tables(key: str) -> bool:
    return key in AFTER_TABLES or key.startswith(PLANE_KEY)


@cache
def _environment() -> jinja2.Environment:
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("calib.report", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
    )
    env.filters["b64"] = lambda data: base64.b64encode(data).decode("ascii")
    return env


def render(report: Report) -> str:
    """The page of ``report``.

    The tables come after the figures 1-4, before the image, the uncertainty
    and difference maps and the planes.
    """
    after = [f for f in report.figures if _after_tables(f.key)]
    before = [f for f in report.figures if not _after_tables(f.key)]
    template = _environment().get_template("report.html")
    return template.render(report=report, before=before, after=after)
