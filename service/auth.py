"""Roles and tokens: which role each route needs and which bearer tokens hold it.

Three roles, each with its own token list (``UNDISTORT_READ_TOKENS``,
``UNDISTORT_WRITE_TOKENS`` — or its former name ``UNDISTORT_API_TOKENS`` —
and ``UNDISTORT_ADMIN_TOKENS``):

========  ==========================================================  ======================
role      routes                                                      open when
========  ==========================================================  ======================
read      every GET/HEAD (maps, profiles, reports, lists, web pages,  no read tokens are set
          docs), and the computing POSTs that store nothing
          (``/undistort``, ``/undistort-points``, ``/distort-points``)
write     the other POST/PUT/PATCH (create, calibrate, import,        no write and no admin
          activate, retry, cancel)                                    tokens are set
admin     DELETE                                                      no admin and no write
                                                                      tokens are set
========  ==========================================================  ======================

A token of a role also holds every role below it. Without admin tokens the
write tokens are the admins (as before roles existed, when one list guarded
every change). ``/healthz``, ``/readyz``, ``/metrics`` and the login page are
always open. :class:`service.middleware.Gate` applies this before a request's
body is read.
"""

from __future__ import annotations

import hmac
from collections.abc import Collection
from dataclasses import dataclass
from enum import IntEnum

from service.settings import Settings


class Role(IntEnum):
    READ = 1
    WRITE = 2
    ADMIN = 3


#: FastAPI's interactive API documentation; read-guarded when ``guard_docs`` is on.
DOCS_PATHS = frozenset({"/docs", "/redoc", "/openapi.json"})
#: The HTML ones: a browser without (valid) credentials is sent to the login form.
DOCS_PAGES = frozenset({"/docs", "/redoc"})
#: The static files (service.web.assets): open, the login page loads its style there.
STATIC_PREFIX = "/static/"
_READ_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def required_role(
    method: str,
    path: str,
    guard_docs: bool = True,
    read_posts: Collection[str] = (),
    open_paths: Collection[str] = (),
) -> Role | None:
    """The role a route (``path`` is its template, like ``/cameras/{camera_id}``) needs;
    ``read_posts`` are the POST routes that change nothing and ``open_paths`` those
    never behind a token, as the routes declare them (:mod:`service.api.rules`).

    Returns:
        None for routes that are always open, else the least role allowed.
    """
    if path in open_paths or (path in DOCS_PATHS and not guard_docs):
        return None
    if path.startswith(STATIC_PREFIX) and method in _READ_METHODS:
        return None
    if method in _READ_METHODS or path in read_posts:
        return Role.READ
    if method == "DELETE":
        return Role.ADMIN
    return Role.WRITE


def token_matches(given: str, tokens: tuple[str, ...]) -> bool:
    """Constant-time check of ``given`` against every token (no early exit)."""
    given_b = given.encode()
    found = False
    for token in tokens:
        found |= hmac.compare_digest(given_b, token.encode())
    return found


@dataclass(frozen=True)
class Tokens:
    """The configured token lists of the three roles."""

    read: tuple[str, ...]
    write: tuple[str, ...]
    admin: tuple[str, ...]

    @classmethod
    def from_settings(cls, settings: Settings) -> Tokens:
        return cls(settings.read_token_set, settings.write_token_set, settings.admin_token_set)

    @property
    def any(self) -> bool:
        return bool(self.read or self.write or self.admin)

    def accepted(self, role: Role) -> tuple[str, ...] | None:
        """The tokens that hold ``role``, or None when the role is open to everyone."""
        if role is Role.READ:
            return self.read + self.write + self.admin if self.read else None
        if role is Role.WRITE:
            return (self.write + self.admin) or None
        return (self.admin or self.write) or None

    def allows(self, role: Role, given: str) -> bool:
        tokens = self.accepted(role)
        return tokens is None or token_matches(given, tokens)

    def role_of(self, given: str) -> Role | None:
        """The highest role ``given`` holds (None: no configured token matches)."""
        best = None
        for role in Role:  # every list is compared, whichever matches
            tokens = self.accepted(role)
            if tokens is not None and token_matches(given, tokens):
                best = role
        return best

    def warnings(self) -> list[str]:
        """What is open although a lower role is guarded (logged at start-up, in /readyz)."""
        if self.read and not (self.write or self.admin):
            return [
                "UNDISTORT_READ_TOKENS is set but no write or admin tokens are: reads need a "
                "token while anyone may create, calibrate, import, activate and DELETE; set "
                "UNDISTORT_WRITE_TOKENS (and UNDISTORT_ADMIN_TOKENS)"
            ]
        return []
