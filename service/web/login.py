"""The web login: ``GET/POST /login`` and ``POST /logout``, and reading its cookies.

A browser cannot send an ``Authorization`` header with a link or an iframe, so
the login form stores the token in a cookie: HttpOnly (no script reads it),
``SameSite=Strict`` (no other site's page sends it) and Secure when the page
came over https. The token keeps its role (:mod:`service.auth`).

Requests that change something and are authenticated by that cookie must also
carry ``X-CSRF-Token`` equal to the second, script-readable cookie
(double-submit): a form posted from another site can set neither. The pages'
script sends it with every call.
"""

from __future__ import annotations

import hmac
import secrets
from typing import Annotated
from urllib.parse import urlencode

from fastapi import APIRouter, Form, Query, Request
from fastapi.responses import HTMLResponse, RedirectResponse
from starlette.datastructures import Headers
from starlette.requests import cookie_parser
from starlette.types import Scope

from service.auth import Tokens
from service.deps import SettingsDep
from service.web import render

router = APIRouter(include_in_schema=False)

TOKEN_COOKIE = "undistort_token"
CSRF_COOKIE = "undistort_csrf"
CSRF_HEADER = "x-csrf-token"
#: How long a login lasts (seconds).
LOGIN_SECONDS = 12 * 3600
#: The HTML pages: without credentials they send the browser to the login form.
WEB_PAGES = frozenset({"/", "/ui/cameras/{camera_id}"})


def credentials(headers: Headers) -> tuple[str | None, bool]:
    """The bearer token of a request and whether it came from the login cookie."""
    auth = headers.get("authorization", "")
    scheme, _, value = auth.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip(), False
    token = cookie_parser(headers.get("cookie", "")).get(TOKEN_COOKIE)
    return (token, True) if token else (None, False)


def csrf_ok(headers: Headers) -> bool:
    cookie = cookie_parser(headers.get("cookie", "")).get(CSRF_COOKIE, "")
    sent = headers.get(CSRF_HEADER, "")
    return bool(cookie) and hmac.compare_digest(cookie.encode(), sent.encode())


def login_url(scope: Scope) -> str:
    target = scope.get("path", "/")
    if scope.get("query_string"):
        target += "?" + scope["query_string"].decode("latin-1")
    return "/login?" + urlencode({"next": target})


def _safe_next(target: str) -> str:
    """A path on this site (never ``//host`` or ``https://host``: no open redirect)."""
    if not target.startswith("/") or target.startswith("//") or "\\" in target:
        return "/"
    return target


def _same_origin(request: Request) -> bool:
    """A form post from a page of this site (browsers send Origin with every POST)."""
    origin = request.headers.get("origin")
    if origin is None or origin == "null":
        return origin is None  # no Origin: not a browser's cross-site form
    host = request.headers.get("host", "")
    return origin.split("://", 1)[-1] == host


@router.get("/login", response_class=HTMLResponse)
def login_page(
    next: Annotated[str, Query(max_length=2000)] = "/",
    error: Annotated[str | None, Query(max_length=20)] = None,
) -> HTMLResponse:
    return render.page(
        "login.html", "undistort: log in", script=False, next=_safe_next(next), error=bool(error)
    )


@router.post("/login")
def login(
    request: Request,
    settings: SettingsDep,
    token: Annotated[str, Form(max_length=4096)],
    next: Annotated[str, Form(max_length=2000)] = "/",
) -> RedirectResponse:
    """Check the token and keep it in the login cookie; back to the page asked for."""
    target = _safe_next(next)
    if not _same_origin(request) or Tokens.from_settings(settings).role_of(token) is None:
        return RedirectResponse(
            "/login?" + urlencode({"next": target, "error": "1"}), status_code=303
        )
    response = RedirectResponse(target, status_code=303)
    secure = request.url.scheme == "https"
    common = {"max_age": LOGIN_SECONDS, "path": "/", "secure": secure, "samesite": "strict"}
    response.set_cookie(TOKEN_COOKIE, token, httponly=True, **common)  # type: ignore[arg-type]
    response.set_cookie(CSRF_COOKIE, secrets.token_urlsafe(32), **common)  # type: ignore[arg-type]
    return response


@router.post("/logout")
def logout(request: Request) -> RedirectResponse:
    response = RedirectResponse("/login", status_code=303)
    if _same_origin(request):
        for name in (TOKEN_COOKIE, CSRF_COOKIE):
            response.delete_cookie(name, path="/", samesite="strict")
    return response
