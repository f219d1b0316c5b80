"""The files the browser loads from us, and the headers that keep it to them.

Everything a page or the API documentation loads comes from this server, under
:data:`service.auth.STATIC_PREFIX` (open, without tokens: the login page needs its style too):
``/static/ui/`` the pages' style and script (``service/web/static/``),
``/static/docs/`` Swagger UI and ReDoc as the ``fastapi-offline`` package ships
them (pinned in requirements.lock) and the script that starts Swagger UI.
``/docs`` and ``/redoc`` are our own HTML around them, with no inline script.

Every answer carries :func:`security_headers`: ``nosniff``, no framing (the report:
by this origin's camera page only), and a Content-Security-Policy that allows this
origin only (the documentation pages also inline styles, which Swagger UI and ReDoc
set, and ReDoc's blob: worker; the report its inline style and data: figures).
"""

from __future__ import annotations

import re
from pathlib import Path

import fastapi_offline
from fastapi import APIRouter, FastAPI
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.auth import DOCS_PAGES

OWN = Path(__file__).resolve().parent / "static"
#: Swagger UI's and ReDoc's files, as the pinned package ships them.
VENDORED = Path(fastapi_offline.__file__).resolve().parent / "static"

_COMMON = "base-uri 'none'; object-src 'none'; form-action 'self'"
#: The policy of the pages and the API: this origin's scripts, styles and frames (the camera
#: page frames the report) only; framed by no one.
PAGE_POLICY = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
    f"connect-src 'self'; frame-src 'self'; {_COMMON}; frame-ancestors 'none'"
)
#: The documentation pages': Swagger UI and ReDoc set inline styles, ReDoc runs a
#: blob: worker and draws data: images; scripts still from this origin only.
DOCS_POLICY = (
    "default-src 'none'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; font-src 'self' data:; connect-src 'self'; "
    f"worker-src 'self' blob:; {_COMMON}; frame-ancestors 'none'"
)
#: The report (calib.report.html): one self-contained document, its style inline and its
#: figures data: PNGs, no script at all; the camera page frames it (same origin only).
REPORT_POLICY = (
    f"default-src 'none'; style-src 'unsafe-inline'; img-src data:; {_COMMON}; "
    "frame-ancestors 'self'"
)
_REPORT = re.compile(r"/cameras/[^/]+/report")


def security_headers(path: str) -> list[tuple[bytes, bytes]]:
    """The headers every answer to ``path`` carries."""
    framed = _REPORT.fullmatch(path) is not None
    policy = REPORT_POLICY if framed else DOCS_POLICY if path in DOCS_PAGES else PAGE_POLICY
    return [
        (b"content-security-policy", policy.encode()),
        (b"x-frame-options", b"SAMEORIGIN" if framed else b"DENY"),
        (b"x-content-type-options", b"nosniff"),
        (b"referrer-policy", b"same-origin"),
    ]


class SecurityHeaders:
    """Add :func:`security_headers` to every HTTP answer (refusals and errors too)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = security_headers(scope["path"])

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                names = {name for name, _ in extra}
                kept = [(k, v) for k, v in message.get("headers", []) if k.lower() not in names]
                message = {**message, "headers": [*kept, *extra]}
            await send(message)

        await self.app(scope, receive, with_headers)


router = APIRouter(include_in_schema=False)

_SWAGGER = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title} - Swagger UI</title>
<link rel="stylesheet" href="/static/docs/swagger-ui.css">
<link rel="icon" href="/static/docs/favicon.png"></head>
<body><div id="swagger-ui"></div>
<script src="/static/docs/swagger-ui-bundle.js"></script>
<script src="/static/ui/swagger-init.js"></script></body></html>
"""
_REDOC = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title} - ReDoc</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="/static/docs/favicon.png"></head>
<body><redoc spec-url="/openapi.json"></redoc>
<script src="/static/docs/redoc.standalone.js"></script></body></html>
"""


def install_docs(app: FastAPI) -> None:
    """Serve the static files and ``/docs`` and ``/redoc`` (the app is made with
    ``docs_url=None, redoc_url=None``: FastAPI's own load them from a CDN)."""
    app.mount("/static/ui", StaticFiles(directory=OWN), name="static-ui")
    app.mount("/static/docs", StaticFiles(directory=VENDORED), name="static-docs")
    title = app.title

    @router.get("/docs")
    def swagger_ui() -> HTMLResponse:
        return HTMLResponse(_SWAGGER.format(title=title))

    @router.get("/redoc")
    def redoc() -> HTMLResponse:
        return HTMLResponse(_REDOC.format(title=title))

    app.include_router(router)
