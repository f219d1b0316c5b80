"""The one place that turns exceptions into responses, in the one JSON error shape.

Every error response has the body ``{"error": code, "detail": text}``.
:class:`~service.errors.ApiError` subclasses answer their own status and code;
library errors (:mod:`calib.errors`) map to 422, storage outages to 503. Routes
raise errors and never build error bodies.
"""

from __future__ import annotations

import logging
import re

import cv2
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from sqlalchemy.exc import DataError, DBAPIError, OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException

from calib.errors import CalibError, InputTooLargeError
from calib.opencv_errors import describe, meaning
from service.errors import (
    ApiError,
    TooLargeError,
    UnauthorizedError,
    UnavailableError,
    UnprocessableError,
)
from service.routing import allowed_methods, flat_routes

log = logging.getLogger(__name__)

#: The code of an error answered by the framework itself (no route ran).
_STATUS_CODES = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    405: "method_not_allowed",
    406: "not_acceptable",
    408: "timeout",
    413: "too_large",
    415: "unsupported_media_type",
    422: "invalid_input",
}
#: OpenCV's own message: "OpenCV(4.x) /path/file.cpp:123: error: (-215:Assertion failed) ...
#: in function 'name'" (source paths and assertion text are not for clients).
_OPENCV_MESSAGE = re.compile(
    r"OpenCV\([^)]*\)\s+\S*:\d+:\s*error:\s*\((-?\d+):([^)]*)\).*?in function '([^']*)'\s*",
    re.DOTALL,
)
#: The internal error's answer (the log has the rest).
_INTERNAL = (500, "internal", "internal error; the server log has the details")


def public_detail(text: str) -> str:
    """``text`` with OpenCV's internal messages put in words (no paths, no assertions)."""

    def say(m: re.Match[str]) -> str:
        return meaning(m.group(3), m.group(0))

    return _OPENCV_MESSAGE.sub(say, text).strip()


def error_body(code: str, detail: str) -> dict[str, str]:
    """The one error shape (the only place an error body is built)."""
    return {"error": code, "detail": public_detail(detail)}


def error_response(
    status: int, code: str, detail: str, headers: dict[str, str] | None = None
) -> JSONResponse:
    return JSONResponse(error_body(code, detail), status_code=status, headers=headers)


def api_error_response(exc: ApiError, headers: dict[str, str] | None = None) -> JSONResponse:
    """The answer to ``exc``: its status and code, ``Retry-After`` when it says when to
    retry, the bearer challenge of a 401; ``headers`` added (the middleware's
    ``Connection: close``)."""
    extra: dict[str, str] = {}
    if isinstance(exc, UnauthorizedError):
        extra["WWW-Authenticate"] = "Bearer"
    if exc.retry_after is not None:
        extra["Retry-After"] = str(exc.retry_after)
    extra.update(headers or {})
    return error_response(exc.status, exc.code, exc.detail, extra or None)


def _validation_detail(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "request"
        parts.append(f"{loc}: {err.get('msg', 'invalid')}")
    return "; ".join(parts) or "invalid request"


def _invalid(detail: str) -> JSONResponse:
    return api_error_response(UnprocessableError(detail))


def install_error_handlers(app: FastAPI) -> None:
    """Register the exception handlers."""

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError) -> JSONResponse:
        return api_error_response(exc)

    @app.exception_handler(CalibError)
    async def _calib_error(request: Request, exc: CalibError) -> JSONResponse:
        return _invalid(str(exc))

    @app.exception_handler(InputTooLargeError)
    async def _too_large(request: Request, exc: InputTooLargeError) -> JSONResponse:
        return api_error_response(TooLargeError(str(exc)))

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        return _invalid(_validation_detail(exc))

    @app.exception_handler(ValidationError)
    async def _model_validation(request: Request, exc: ValidationError) -> JSONResponse:
        # a body validated in a worker thread (the big ones are not parsed on the event loop)
        errors = RequestValidationError(exc.errors(include_url=False))
        return _invalid(_validation_detail(errors))

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = _STATUS_CODES.get(exc.status_code, "error")
        headers = dict(getattr(exc, "headers", None) or {})
        if exc.status_code == 405:
            routes = flat_routes(request.app.router)
            headers["Allow"] = ", ".join(allowed_methods(routes, request.scope))
        return error_response(exc.status_code, code, str(exc.detail), headers or None)

    @app.exception_handler(RecursionError)
    async def _too_deep(request: Request, exc: RecursionError) -> JSONResponse:
        return _invalid("the document is nested too deeply")

    @app.exception_handler(cv2.error)
    async def _opencv(request: Request, exc: cv2.error) -> JSONResponse:
        log.warning("OpenCV refused a request's input: %s", exc)
        if getattr(exc, "func", "") == "validateInputImageSize":
            return api_error_response(TooLargeError(describe(exc)))
        return _invalid(describe(exc))

    @app.exception_handler(DataError)
    async def _db_data(request: Request, exc: DataError) -> JSONResponse:
        # the database refused a value the validation let through (say a NUL on PostgreSQL)
        log.warning("database refused a value: %s", exc.orig)
        return _invalid("a value cannot be stored (out of range)")

    @app.exception_handler(Exception)
    async def _last_resort(request: Request, exc: Exception) -> JSONResponse:
        log.error("unhandled error", exc_info=exc)
        return error_response(*_INTERNAL)

    @app.exception_handler(OperationalError)
    async def _db_down(request: Request, exc: OperationalError) -> JSONResponse:
        log.warning("database unavailable: %s", exc.orig)
        return api_error_response(UnavailableError("the database is unavailable; retry later"))

    @app.exception_handler(DBAPIError)
    async def _db_error(request: Request, exc: DBAPIError) -> JSONResponse:
        if exc.connection_invalidated:
            return api_error_response(
                UnavailableError("the database connection was lost; retry later")
            )
        log.exception("database error")
        return error_response(500, "internal", "internal database error")
