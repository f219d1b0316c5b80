"""ASGI middleware: the gate (auth and body limits before the body is read) and metrics."""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass
from typing import Any
from urllib.parse import quote

from starlette.datastructures import Headers
from starlette.exceptions import HTTPException
from starlette.responses import RedirectResponse
from starlette.routing import Router
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.rules import Open, ReadOnly, WebPage, paths_with
from service.auth import DOCS_PAGES, Tokens, required_role
from service.credentials import clear_login_cookies, credentials, csrf_ok, login_url
from service.errors import ForbiddenError, TooLargeError, UnauthorizedError
from service.handlers import api_error_response
from service.metrics import Metrics
from service.routing import RouteFinder


@dataclass(frozen=True)
class BodyRules:
    """How much body a route may send, and how long it may take."""

    #: Bytes per route (``(method, path template)``); routes not listed get ``default``.
    limits: dict[tuple[str, str], int]
    default: int
    #: Seconds the client may pause between two pieces of the body.
    idle_seconds: float
    #: Seconds the whole body may take.
    total_seconds: float


class Gate:
    """Authentication, then the body limits, before the route reads a byte of the body.

    The route is found from the path and method alone (as the router will);
    :func:`service.auth.required_role` says which role it needs and the token
    comes from the ``Authorization: Bearer`` header or the web login's cookie.
    A refused request is answered at once with ``Connection: close`` and its
    body is never read. Then the body is held to the route's byte limit (a
    declared ``Content-Length`` over it is refused at once, otherwise bytes
    are counted as they arrive) and to the read timeouts.
    """

    def __init__(
        self,
        app: ASGIApp,
        router: Router,
        tokens: Tokens,
        guard_docs: bool,
        body: BodyRules,
    ) -> None:
        self.app = app
        finder = RouteFinder(router)
        self.routes, self.route_of = finder.routes, finder.route_of
        self.remembered_route = finder.remembered_route
        self.read_posts = paths_with(self.routes, ReadOnly)
        self.open_paths = paths_with(self.routes, Open)
        self.tokens = tokens
        self.guard_docs = guard_docs
        self.body = body
        #: The route templates of the HTML pages: without credentials, a redirect to the login.
        self.web_pages = paths_with(self.routes, WebPage) | DOCS_PAGES

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        method = scope["method"]
        path, takes_method = self.route_of(scope)
        # a known path with another method is a 405 that runs nothing and reads no body
        refusal = None if path and not takes_method else self._refusal(scope, method, path)
        if refusal is not None:
            await refusal(scope, receive, send)
            return
        limit = self.body.limits.get((method, path or ""), self.body.default)
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > limit:
                    await _too_large(limit)(scope, receive, send)
                    return
        await self.app(scope, self._bounded(receive, limit), send)

    def _refusal(self, scope: Scope, method: str, path: str | None) -> ASGIApp | None:
        # a path no route answers is guarded by its method too: a 404 says nothing to strangers
        role = required_role(
            method, path or scope["path"], self.guard_docs, self.read_posts, self.open_paths
        )
        if role is None or self.tokens.accepted(role) is None:
            return None
        headers = Headers(scope=scope)
        given, from_cookie = credentials(headers)
        if given is None:
            if method in ("GET", "HEAD") and path in self.web_pages:
                return RedirectResponse(login_url(scope), status_code=303)
            return _refused(
                UnauthorizedError(
                    "this request needs 'Authorization: Bearer <token>' (or the web login)"
                )
            )
        if not self.tokens.allows(role, given):
            if from_cookie and method in ("GET", "HEAD") and path in self.web_pages:
                # a stale login cookie (its token was revoked): log in again, not a 403
                stale = RedirectResponse(login_url(scope), status_code=303)
                clear_login_cookies(stale)
                return stale
            return _refused(
                ForbiddenError(
                    f"the token does not hold the {role.name.lower()} role this request needs"
                )
            )
        if from_cookie and method not in ("GET", "HEAD", "OPTIONS") and not csrf_ok(headers):
            return _refused(
                ForbiddenError(
                    "a request authenticated by the login cookie needs the X-CSRF-Token header"
                )
            )
        return None

    def _bounded(self, receive: Receive, limit: int) -> Receive:
        seen = 0
        done = False
        deadline = time.monotonic() + self.body.total_seconds

        async def bounded() -> Message:
            nonlocal seen, done
            if done:  # after the body: a wait for the disconnect, unbounded
                return await receive()
            timeout = min(self.body.idle_seconds, deadline - time.monotonic())
            try:
                message = await asyncio.wait_for(receive(), timeout=max(timeout, 0.0))
            except TimeoutError:
                raise HTTPException(
                    408,
                    f"the request body did not arrive in time (at most "
                    f"{self.body.idle_seconds:g} s between pieces, "
                    f"{self.body.total_seconds:g} s in all)",
                    {"Connection": "close"},
                ) from None
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise HTTPException(413, _too_large_detail(limit), {"Connection": "close"})
                done = not message.get("more_body", False)
            else:
                done = True
            return message

        return bounded


def _too_large_detail(limit: int) -> str:
    return f"request body larger than the limit of {limit} bytes for this route"


def _refused(exc: UnauthorizedError | ForbiddenError | TooLargeError) -> ASGIApp:
    """The answer to a request refused before its body is read (the connection closes,
    so the unread body cannot be taken for the next request)."""
    return api_error_response(exc, {"Connection": "close"})


def _too_large(limit: int) -> ASGIApp:
    return _refused(TooLargeError(_too_large_detail(limit)))


class RecordMetrics:
    """Count requests and time them per route template (not per raw path)."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        status = [500]

        async def send_status(message: Message) -> None:
            if message["type"] == "http.response.start":
                status[0] = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, send_status)
        finally:
            route: Any = scope.get("route")
            path = getattr(route, "path", None) or "unmatched"
            self.metrics.observe_request(
                scope["method"], path, status[0], time.perf_counter() - start
            )


class HttpSemantics:
    """HEAD on every GET route, and the trailing-slash redirect without the Host header.

    A HEAD request is routed as a GET and its body dropped (the headers, with
    the GET's Content-Length, are sent). A path with a trailing slash that only
    matches without it is redirected (307) with a relative ``Location``, so the
    answer never names a host the client made up.
    """

    def __init__(self, app: ASGIApp, router: Router) -> None:
        self.app = app
        self.finder = RouteFinder(router)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path: str = scope["path"]
        if path != "/" and path.endswith("/") and not self.finder.matches(scope):
            bare = "/" + path.strip("/")
            if not bare.startswith("//") and self.finder.matches({**scope, "path": bare}):
                query = scope.get("query_string", b"").decode("latin-1")
                location = quote(bare) + (f"?{query}" if query else "")
                await RedirectResponse(location, status_code=307)(scope, receive, send)
                return
        if scope["method"] != "HEAD":
            await self.app(scope, receive, send)
            return

        async def headers_only(message: Message) -> None:
            if message["type"] == "http.response.body":
                message = {**message, "body": b""}
            await send(message)

        await self.app({**scope, "method": "GET"}, receive, headers_only)
