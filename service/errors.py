"""The service's errors and the one place that turns exceptions into responses.

Every error response has the body ``{"error": code, "detail": text}``.
Library errors (:mod:`calib.errors`) map to 422, storage outages to 503;
routes raise :class:`ApiError` subclasses and never build error bodies.
"""

from __future__ import annotations

import logging
import re
from typing import ClassVar

import cv2
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from sqlalchemy.exc import DataError, DBAPIError, OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from calib.errors import CalibError

log = logging.getLogger(__name__)


class ApiError(Exception):
    """An error with an HTTP status and a stable machine-readable code."""

    status: ClassVar[int] = 400
    code: ClassVar[str] = "bad_request"

    def __init__(self, detail: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.headers = headers


class NotFoundError(ApiError):
    status, code = 404, "not_found"


class ConflictError(ApiError):
    status, code = 409, "conflict"


class UnprocessableError(ApiError):
    status, code = 422, "invalid_input"


class TooLargeError(ApiError):
    status, code = 413, "too_large"


class UnsupportedMediaTypeError(ApiError):
    status, code = 415, "unsupported_media_type"


class UnauthorizedError(ApiError):
    status, code = 401, "unauthorized"


class ForbiddenError(ApiError):
    status, code = 403, "forbidden"


class UnavailableError(ApiError):
    status, code = 503, "unavailable"


class TooManyJobsError(ApiError):
    """One camera has as many live jobs as it may (429; Retry-After says when to retry)."""

    status, code = 429, "too_many_jobs"


class QueueFullError(ApiError):
    """The calibration queue is full (503; Retry-After says when to retry)."""

    status, code = 503, "queue_full"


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


#: What an OpenCV function's refusal means for a client, where it is known.
_OPENCV_MEANING = {
    "validateInputImageSize": "the image declares more pixels than the decoder's limit",
}


def public_detail(text: str) -> str:
    """``text`` with OpenCV's internal messages put in words (no paths, no assertions)."""

    def say(m: re.Match[str]) -> str:
        meaning = _OPENCV_MEANING.get(m.group(3))
        if meaning is not None:
            return meaning
        return f"OpenCV's {m.group(3)} refused the input ({m.group(2).strip().lower()})"

    return _OPENCV_MESSAGE.sub(say, text).strip()


def error_response(
    status: int, code: str, detail: str, headers: dict[str, str] | None = None
) -> JSONResponse:
    body = {"error": code, "detail": public_detail(detail)}
    return JSONResponse(body, status_code=status, headers=headers)


def allowed_methods(request: Request) -> list[str]:
    """Every method some route of the request's path answers (a 405's ``Allow``)."""
    from service.middleware import flat_routes

    methods: set[str] = set()
    for route in flat_routes(request.app.router):
        if route.matches(request.scope)[0] is not Match.NONE:
            methods |= set(getattr(route, "methods", None) or ())
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)


def _validation_detail(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "request"
        parts.append(f"{loc}: {err.get('msg', 'invalid')}")
    return "; ".join(parts) or "invalid request"


def install_error_handlers(app: FastAPI) -> None:
    """Register the exception handlers (the only place error bodies are made)."""

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError) -> JSONResponse:
        return error_response(exc.status, exc.code, exc.detail, exc.headers)

    @app.exception_handler(CalibError)
    async def _calib_error(request: Request, exc: CalibError) -> JSONResponse:
        return error_response(422, "invalid_input", str(exc))

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        return error_response(422, "invalid_input", _validation_detail(exc))

    @app.exception_handler(ValidationError)
    async def _model_validation(request: Request, exc: ValidationError) -> JSONResponse:
        # a body validated in a worker thread (the big ones are not parsed on the event loop)
        errors = RequestValidationError(exc.errors(include_url=False))
        return error_response(422, "invalid_input", _validation_detail(errors))

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = _STATUS_CODES.get(exc.status_code, "error")
        headers = dict(getattr(exc, "headers", None) or {})
        if exc.status_code == 405:
            headers["Allow"] = ", ".join(allowed_methods(request))
        return error_response(exc.status_code, code, str(exc.detail), headers or None)

    @app.exception_handler(RecursionError)
    async def _too_deep(request: Request, exc: RecursionError) -> JSONResponse:
        return error_response(422, "invalid_input", "the document is nested too deeply")

    @app.exception_handler(cv2.error)
    async def _opencv(request: Request, exc: cv2.error) -> JSONResponse:
        log.warning("OpenCV refused a request's input: %s", exc)
        if getattr(exc, "func", "") == "validateInputImageSize":
            return error_response(413, "too_large", str(exc))
        return error_response(422, "invalid_input", str(exc))

    @app.exception_handler(DataError)
    async def _db_data(request: Request, exc: DataError) -> JSONResponse:
        # the database refused a value the validation let through (say a NUL on PostgreSQL)
        log.warning("database refused a value: %s", exc.orig)
        return error_response(422, "invalid_input", "a value cannot be stored (out of range)")

    @app.exception_handler(Exception)
    async def _last_resort(request: Request, exc: Exception) -> JSONResponse:
        log.error("unhandled error", exc_info=exc)
        return error_response(500, "internal", "internal error; the server log has the details")

    @app.exception_handler(OperationalError)
    async def _db_down(request: Request, exc: OperationalError) -> JSONResponse:
        log.warning("database unavailable: %s", exc.orig)
        return error_response(503, "unavailable", "the database is unavailable; retry later")

    @app.exception_handler(DBAPIError)
    async def _db_error(request: Request, exc: DBAPIError) -> JSONResponse:
        if exc.connection_invalidated:
            return error_response(
                503, "unavailable", "the database connection was lost; retry later"
            )
        log.exception("database error")
        return error_response(500, "internal", "internal database error")
