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

    from calib.report.document import Report  # the page renders one; Report.html() calls it


#: The figures shown after the tables (item 5), in report order.
AFTER_TABLES = ("image", "uncertainty", "diff")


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

    The tables come after the figures 1-4, before the image and the uncertainty
    and difference maps.
    """
    before = [f for f in report.figures if f.key not in AFTER_TABLES]
    after = [f for f in report.figures if f.key in AFTER_TABLES]
    template = _environment().get_template("report.html")
    return template.render(report=report, before=before, after=after)
