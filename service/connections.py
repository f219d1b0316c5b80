"""The HTTP connections of ``undistort serve``: uvicorn's protocol with slow-client bounds.

uvicorn closes idle keep-alive connections (``timeout_keep_alive``), but it
waits forever for a request head that never completes, keeps every connection
it accepts (each one a file descriptor; its ``limit_concurrency`` answers a
plain-text 503 only once a request head has arrived) and answers a request it
cannot parse in plain text. :class:`GuardedHttpToolsProtocol` adds, per connection:

- a deadline for the request head (``UNDISTORT_HEADER_TIMEOUT_SECONDS``, from
  the connection's start or the request's first byte): past it, 408 and close;
- a bound on the bytes of the request head (``UNDISTORT_MAX_HEADER_BYTES``): 431;
- bounds on open connections, in all (``UNDISTORT_MAX_CONNECTIONS``) and per
  client address (``UNDISTORT_MAX_CONNECTIONS_PER_CLIENT``): 503 and close at once;
- the project's JSON error body on uvicorn's own 400 (a request it cannot parse).

The body's pace is the Gate middleware's business (:mod:`service.middleware`).
The limits come from :class:`service.settings.Settings` (the environment),
read once per process when the first connection arrives.
"""

from __future__ import annotations

import asyncio
import functools
import json
from collections import Counter
from typing import Any, ClassVar

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from service.handlers import error_body
from service.settings import Settings


@functools.cache
def _settings() -> Settings:
    return Settings()


def _answer(status: int, reason: str, code: str, detail: str, extra: str = "") -> bytes:
    """A whole HTTP/1.1 response with the project's JSON error body, then close."""
    body = json.dumps(error_body(code, detail)).encode()
    head = (
        f"HTTP/1.1 {status} {reason}\r\ncontent-type: application/json\r\n"
        f"content-length: {len(body)}\r\nconnection: close\r\n{extra}\r\n"
    )
    return head.encode() + body


class GuardedHttpToolsProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with a request-head deadline and connection bounds."""

    #: Open connections per client address, in this process (the event loop's thread only).
    per_client: ClassVar[Counter[str]] = Counter()

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._head_timer: asyncio.TimerHandle | None = None
        self._head_bytes = 0  # of the request line and headers, as parsed
        self._raw_bytes = 0  # received while the head is incomplete
        self._address: str | None = None
        self._closed_by_us = False

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        settings = _settings()
        address = self.client[0] if self.client else ""
        if len(self.connections) > settings.max_connections:
            self._refuse("the server has as many connections as it takes")
            return
        if self.per_client[address] >= settings.max_connections_per_client:
            self._refuse("this client has as many connections open as one client may")
            return
        self.per_client[address] += 1
        self._address = address
        self._arm_head_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_head_timer()
        if self._address is not None:
            self.per_client[self._address] -= 1
            if self.per_client[self._address] <= 0:
                del self.per_client[self._address]
            self._address = None
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._closed_by_us:
            return
        in_head = self._head_timer is not None
        super().data_received(data)
        if in_head and self._head_timer is not None:  # still in the head: a head sent slowly
            self._raw_bytes += len(data)
            if self._raw_bytes > _settings().max_header_bytes:
                self._head_too_large()

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._head_bytes = self._raw_bytes = 0
        self._arm_head_timer()

    def on_url(self, url: bytes) -> None:
        self._head_bytes += len(url)
        super().on_url(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        self._head_bytes += len(name) + len(value) + 4
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        self._cancel_head_timer()
        if self._head_bytes > _settings().max_header_bytes:
            self._head_too_large()
        if not self._closed_by_us:
            super().on_headers_complete()

    def on_body(self, body: bytes) -> None:
        if not self._closed_by_us:
            super().on_body(body)

    def on_message_complete(self) -> None:
        if not self._closed_by_us:
            super().on_message_complete()

    def _head_too_large(self) -> None:
        self._cancel_head_timer()
        limit = _settings().max_header_bytes
        self._close_with(
            _answer(
                431,
                "Request Header Fields Too Large",
                "too_large",
                f"the request line and headers are over {limit} bytes",
            )
        )

    def _arm_head_timer(self) -> None:
        if self._head_timer is None and not self._closed_by_us:  # one deadline, not one per byte
            self._head_timer = self.loop.call_later(
                _settings().header_timeout_seconds, self._head_timed_out
            )

    def _cancel_head_timer(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_timed_out(self) -> None:
        self._head_timer = None
        seconds = _settings().header_timeout_seconds
        self._close_with(
            _answer(
                408,
                "Request Timeout",
                "timeout",
                f"the request line and headers did not arrive within {seconds:g} s",
            )
        )

    def send_400_response(self, msg: str) -> None:
        """uvicorn's answer to a request it cannot parse, as the JSON error body."""
        self._close_with(_answer(400, "Bad Request", "bad_request", msg))

    def _refuse(self, detail: str) -> None:
        self._close_with(
            _answer(503, "Service Unavailable", "unavailable", detail, "retry-after: 1\r\n")
        )

    def _close_with(self, response: bytes) -> None:
        self._closed_by_us = True
        if not self.transport.is_closing():
            self.transport.write(response)
            self.transport.close()
