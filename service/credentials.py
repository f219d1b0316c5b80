"""A request's credentials: the bearer token, or the web login's cookies.

A browser cannot send an ``Authorization`` header with a link or an iframe, so
the login form (:mod:`service.web.login`) stores the token in a cookie: HttpOnly
(no script reads it), ``SameSite=Strict`` (no other site's page sends it) and
Secure when the page came over https. The token keeps its role (:mod:`service.auth`).

Requests that change something and are authenticated by that cookie must also
carry ``X-CSRF-Token`` equal to the second, script-readable cookie
(double-submit): a form posted from another site can set neither. The pages'
script sends it with every call.
"""

from __future__ import annotations

import hmac
import secrets
from urllib.parse import urlencode

from starlette.datastructures import Headers
from starlette.requests import cookie_parser
from starlette.responses import Response
from starlette.types import Scope

TOKEN_COOKIE = "undistort_token"
CSRF_COOKIE = "undistort_csrf"
CSRF_HEADER = "x-csrf-token"
#: How long a login lasts (seconds).
LOGIN_SECONDS = 12 * 3600


def credentials(headers: Headers) -> tuple[str | None, bool]:
    """The bearer token of a request and whether it came from the login cookie."""
    auth = headers.get("authorization", "")
    scheme, _, value = auth.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip(), False
    token = cookie_parser(headers.get("cookie", "")).get(TOKEN_COOKIE)
    return (token, True) if token else (None, False)


def csrf_ok(headers: Headers) -> bool:
    """Whether the request's ``X-CSRF-Token`` equals its CSRF cookie."""
    cookie = cookie_parser(headers.get("cookie", "")).get(CSRF_COOKIE, "")
    sent = headers.get(CSRF_HEADER, "")
    return bool(cookie) and hmac.compare_digest(cookie.encode(), sent.encode())


def login_url(scope: Scope) -> str:
    """The login form, sending the browser back to the page of ``scope`` once logged in."""
    target = scope.get("path", "/")
    if scope.get("query_string"):
        target += "?" + scope["query_string"].decode("latin-1")
    return "/login?" + urlencode({"next": target})


def set_login_cookies(response: Response, token: str, secure: bool) -> None:
    """Keep ``token`` in the login cookie, with a fresh CSRF cookie beside it."""
    for name, value, httponly in (
        (TOKEN_COOKIE, token, True),
        (CSRF_COOKIE, secrets.token_urlsafe(32), False),
    ):
        response.set_cookie(
            name,
            value,
            max_age=LOGIN_SECONDS,
            path="/",
            secure=secure,
            httponly=httponly,
            samesite="strict",
        )


def clear_login_cookies(response: Response) -> None:
    for name in (TOKEN_COOKIE, CSRF_COOKIE):
        response.delete_cookie(name, path="/", samesite="strict")
