"""Which route answers a request: found from the method and path alone, before the body.

The middleware needs it before the router runs (the role a route needs, its body
limit, the trailing-slash redirect) and the error handlers for a 405's ``Allow``.
"""

from __future__ import annotations

import functools

from starlette.routing import BaseRoute, Match, Router
from starlette.types import Scope

#: (method, path) pairs whose route a :class:`RouteFinder` remembers, and the longest path
#: it remembers (a path names a camera, so there are many; a longer one is looked up every time).
ROUTE_MEMO_SIZE, ROUTE_MEMO_PATH = 4096, 256


def flat_routes(router: Router) -> list[BaseRoute]:
    """The routes of ``router`` with the included routers' routes in their place."""
    out: list[BaseRoute] = []
    for route in router.routes:
        included = getattr(route, "original_router", None)  # FastAPI's include_router
        out.extend(flat_routes(included) if included is not None else [route])
    return out


def route_path(routes: list[BaseRoute], scope: Scope) -> tuple[str | None, bool]:
    """The template of the route that answers ``scope`` and whether it takes the method
    (None: no route has the path; a 404 follows. False: a 405 follows)."""
    partial = None
    for route in routes:
        match, _ = route.matches(scope)
        if match is Match.FULL:
            return str(getattr(route, "path", "")), True
        if match is Match.PARTIAL and partial is None:
            partial = str(getattr(route, "path", ""))
    return partial, False


def allowed_methods(routes: list[BaseRoute], scope: Scope) -> list[str]:
    """Every method some route of the request's path answers (a 405's ``Allow``)."""
    methods: set[str] = set()
    for route in routes:
        if route.matches(scope)[0] is not Match.NONE:
            methods |= set(getattr(route, "methods", None) or ())
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)


class RouteFinder:
    """:func:`route_path` over an app's routes, remembered per method and path (the
    routes are fixed once the app is built, so the answer for a path is too)."""

    def __init__(self, router: Router) -> None:
        self.routes = flat_routes(router)
        self.remembered_route = functools.lru_cache(maxsize=ROUTE_MEMO_SIZE)(self._route)

    def _route(self, method: str, path: str, root_path: str) -> tuple[str | None, bool]:
        scope = {"type": "http", "method": method, "path": path, "root_path": root_path}
        return route_path(self.routes, scope)

    def route_of(self, scope: Scope) -> tuple[str | None, bool]:
        """:func:`route_path` for ``scope``."""
        method, path, root_path = scope["method"], scope["path"], scope.get("root_path", "")
        if len(path) > ROUTE_MEMO_PATH:
            return self._route(method, path, root_path)
        return self.remembered_route(method, path, root_path)

    def matches(self, scope: Scope) -> bool:
        """Whether some route has the path of ``scope`` (with any method)."""
        return route_path(self.routes, scope)[0] is not None
