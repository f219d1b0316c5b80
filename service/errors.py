"""The service's errors: exception classes only, on the ground floor.

Each class names, in its class statement, the HTTP status and the stable
machine-readable code its answer carries; :mod:`service.handlers` turns them (and library, validation and storage
errors) into the one JSON error shape. Nothing here imports a framework, so the
store, the jobs and the routes can all raise them.
"""

from __future__ import annotations

from typing import Any, ClassVar


class ApiError(Exception):
    """An error with an HTTP status and a stable machine-readable code.

    A subclass gives both as class keywords:
    ``class NotFoundError(ApiError, status=404, code="not_found")``.

    Args:
        detail: what went wrong, for the client.
        retry_after: seconds after which the same request may succeed (the
            answer's ``Retry-After``), where that is known.
    """

    status: ClassVar[int] = 400
    code: ClassVar[str] = "bad_request"

    def __init_subclass__(cls, *, status: int, code: str, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.status, cls.code = status, code

    def __init__(self, detail: str, retry_after: int | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.retry_after = retry_after


class NotFoundError(ApiError, status=404, code="not_found"):
    """No camera, profile version, job or verification of that id."""


class ConflictError(ApiError, status=409, code="conflict"):
    """The request contradicts what is stored (an existing camera, a job that has ended)."""


class UnprocessableError(ApiError, status=422, code="invalid_input"):
    """Input that is well formed but not usable (bad parameters, an undecodable image)."""


class TooLargeError(ApiError, status=413, code="too_large"):
    """A body, image or job past its configured bound."""


class UnsupportedMediaTypeError(ApiError, status=415, code="unsupported_media_type"):
    """A body of a media type the route does not take."""


class UnauthorizedError(ApiError, status=401, code="unauthorized"):
    """No credentials (the answer challenges for a bearer token)."""


class ForbiddenError(ApiError, status=403, code="forbidden"):
    """Credentials whose role may not do this."""


class UnavailableError(ApiError, status=503, code="unavailable"):
    """The database, or the memory budget of map builds, is out of reach for now."""


class TooManyJobsError(ApiError, status=429, code="too_many_jobs"):
    """One camera has as many live jobs as it may (429; ``retry_after`` says when to retry)."""


class QueueFullError(ApiError, status=503, code="queue_full"):
    """The job queue is full (503; ``retry_after`` says when to retry)."""
