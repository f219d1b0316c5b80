"""The one error shape, and the headers the HTTP layer adds to a domain error."""

from __future__ import annotations

import json

from service.errors import ForbiddenError, QueueFullError, TooManyJobsError, UnauthorizedError
from service.handlers import api_error_response, error_body


def test_retry_after_becomes_the_header() -> None:
    for exc, status in (
        (QueueFullError("full", retry_after=7), 503),
        (TooManyJobsError("n", 3), 429),
    ):
        response = api_error_response(exc)
        assert response.status_code == status
        assert response.headers["retry-after"] == str(exc.retry_after)


def test_unauthorized_challenges_and_forbidden_does_not() -> None:
    response = api_error_response(UnauthorizedError("who?"), {"Connection": "close"})
    assert response.status_code == 401
    assert response.headers["www-authenticate"] == "Bearer"
    assert response.headers["connection"] == "close"
    assert json.loads(response.body) == {"error": "unauthorized", "detail": "who?"}
    forbidden = api_error_response(ForbiddenError("no"))
    assert forbidden.status_code == 403 and "www-authenticate" not in forbidden.headers
    assert "retry-after" not in forbidden.headers


def test_error_body_hides_opencv_paths() -> None:
    text = (
        "OpenCV(4.9.0) /io/opencv/modules/imgproc/src/resize.cpp:4152: error: "
        "(-215:Assertion failed) !ssize.empty() in function 'resize'\n"
    )
    body = error_body("invalid_input", text)
    assert body["error"] == "invalid_input" and "/io/" not in body["detail"]
    assert "resize" in body["detail"]
