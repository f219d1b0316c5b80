"""The service's errors: exception classes only, on the ground floor.

Each class names the HTTP status and the stable machine-readable code its answer
carries; :mod:`service.handlers` turns them (and library, validation and storage
errors) into the one JSON error shape. Nothing here imports a framework, so the
store, the jobs and the routes can all raise them.
"""

from __future__ import annotations

from typing import ClassVar


class ApiError(Exception):
    """An error with an HTTP status and a stable machine-readable code.

    Args:
        detail: what went wrong, for the client.
        retry_after: seconds after which the same request may succeed (the
            answer's ``Retry-After``), where that is known.
    """

    status: ClassVar[int] = 400
    code: ClassVar[str] = "bad_request"

    def __init__(self, detail: str, retry_after: int | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.retry_after = retry_after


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
    """No credentials (the answer challenges for a bearer token)."""

    status, code = 401, "unauthorized"


class ForbiddenError(ApiError):
    status, code = 403, "forbidden"


class UnavailableError(ApiError):
    status, code = 503, "unavailable"


class TooManyJobsError(ApiError):
    """One camera has as many live jobs as it may (429; ``retry_after`` says when to retry)."""

    status, code = 429, "too_many_jobs"


class QueueFullError(ApiError):
    """The job queue is full (503; ``retry_after`` says when to retry)."""

    status, code = 503, "queue_full"
