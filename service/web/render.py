"""The web pages' templates (``service/web/templates/``) rendered through Jinja2, autoescaped.

Every value a page shows reaches it as template data and is escaped by Jinja2;
no route builds HTML strings. The style and script are files of
``service/web/static/`` the pages load from this server (:mod:`service.web.assets`:
no inline script or style, no other origin).
"""

from __future__ import annotations

from functools import cache
from typing import Any

import jinja2
from fastapi.responses import HTMLResponse


@cache
def environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.PackageLoader("service.web", "templates"),
        autoescape=jinja2.select_autoescape(["html"]),
        undefined=jinja2.StrictUndefined,
        trim_blocks=False,
    )


def page(
    template: str, title: str, *, logout: bool = False, script: bool = True, **data: Any
) -> HTMLResponse:
    """The page ``template`` (a file of ``templates/``) filled with ``data``."""
    html = (
        environment()
        .get_template(template)
        .render(title=title, logout=logout, script=script, **data)
    )
    return HTMLResponse(html)
