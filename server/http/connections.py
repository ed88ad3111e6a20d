"""Connection limits of the HTTP server: slow clients, idle connections, message sizes.

uvicorn closes a keep-alive connection that stays idle after a response, but a client
that sends its request headers one byte at a time (or opens a connection and sends
nothing) holds the connection for ever. :func:`guarded_http_protocol` returns uvicorn's
httptools protocol with a deadline on the request headers: a connection whose headers
are not complete ``header_timeout_s`` after it opened (or after its previous response)
is closed. The body's own deadline is :class:`server.http.request_limits.RequestGuard`'s.

The same protocol keeps capacity for the stop (finding: 520 connections dribbling a
header, or 520 idle WebSockets, made every request answer 503, Stop and the page
included):

- **Waiting connections.** A connection waiting for a request's head (a new one, a
  keep-alive one between requests, or a client dribbling its header) costs nothing to
  close: at most :data:`MAX_WAITING` are kept, and a new connection beyond that closes
  the one that has waited longest. An attacker's dribbled headers are pushed out by
  fresh connections instead of holding the port.
- **Per address.** One client address holds at most :data:`MAX_PER_ADDRESS`
  connections; beyond, the new connection closes that address's longest-waiting one, or
  is itself closed when all of them are in the middle of a request.
- **The stop is never refused.** ``POST /api/estop`` and ``POST /api/sessions/{id}/stop``
  are served beyond uvicorn's concurrency limit (which answers 503 to anything else).

:func:`uvicorn_options` gathers every limit for ``uvicorn.Config``.
"""

from __future__ import annotations

import asyncio
import logging
import re
from typing import Any, ClassVar

log = logging.getLogger("orthosis.server")

HEADER_TIMEOUT_S = 10.0
"""Longest time a client may take to send a request's headers."""

KEEP_ALIVE_S = 5.0
"""An idle keep-alive connection is closed after this long."""

MAX_CONNECTIONS = 500
"""Concurrent connections and requests above which uvicorn answers 503."""

MAX_HEADER_BYTES = 16 * 1024
"""Largest request head (request line and headers)."""

WS_MAX_MESSAGE_BYTES = 1024 * 1024
"""Largest WebSocket message a client may send (the viewer's camera messages are small)."""

MAX_WAITING = 128
"""Connections waiting for a request's head at once (the longest waiting is closed beyond)."""

MAX_PER_ADDRESS = 160
"""Connections one client address may hold (well under :data:`MAX_CONNECTIONS`)."""

_STOP_PATH = re.compile(rb"^/api/(estop|sessions/\d{1,16}/stop)(\?|$)")
"""Requests served beyond the concurrency limit (with ``POST``)."""


_HEAD_TOO_LARGE = (
    b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-type: application/json\r\n"
    b'content-length: 43\r\nconnection: close\r\n\r\n{"detail": "request headers are too large"}'
)


def guarded_http_protocol(
    header_timeout_s: float = HEADER_TIMEOUT_S,
    max_header_bytes: int = MAX_HEADER_BYTES,
    *,
    max_waiting: int = MAX_WAITING,
    max_per_address: int = MAX_PER_ADDRESS,
) -> type[asyncio.Protocol] | None:
    """uvicorn's httptools protocol with a deadline and a size limit on the request headers, and room for the stop.

    Each call makes a protocol class of its own: its bookkeeping (waiting connections,
    connections per address) is one server's.

    Returns None when httptools is not installed (uvicorn then picks h11, whose head size
    limit is ``h11_max_incomplete_event_size``).
    """
    try:
        from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
    except ImportError:  # pragma: no cover - uvicorn[standard] brings httptools
        log.warning("httptools is not installed: no deadline on request headers")
        return None

    class HeaderDeadlineProtocol(HttpToolsProtocol):
        """Closes the connection when a request's headers take longer than the deadline; keeps room for the stop."""

        _header_timer: asyncio.TimerHandle | None = None
        _head_bytes = 0
        _address = ""
        waiting: ClassVar[dict[Any, None]] = {}
        """Connections waiting for a request's head, longest waiting first (this server's)."""
        by_address: ClassVar[dict[str, dict[Any, None]]] = {}
        """This server's HTTP connections per client address, oldest first."""

        def _arm(self) -> None:
            self._disarm()
            self._head_bytes = 0
            self._header_timer = self.loop.call_later(header_timeout_s, self._headers_late)
            self.waiting[self] = None

        def _disarm(self) -> None:
            self.waiting.pop(self, None)
            if self._header_timer is not None:
                self._header_timer.cancel()
                self._header_timer = None

        def _headers_late(self) -> None:
            self._header_timer = None
            self._drop()

        def _drop(self) -> None:
            self._disarm()
            if not self.transport.is_closing():
                self.transport.close()

        def _forget(self) -> None:
            self._disarm()
            mine = self.by_address.get(self._address)
            if mine is not None:
                mine.pop(self, None)
                if not mine:
                    del self.by_address[self._address]

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._address = self.client[0] if self.client else ""
            mine = self.by_address.setdefault(self._address, {})
            mine[self] = None
            self._arm()
            if len(mine) > max_per_address:
                oldest = next((c for c in mine if c in self.waiting and c is not self), None)
                (oldest or self)._drop()
            if len(self.waiting) > max_waiting:
                next(iter(self.waiting))._drop()

        def data_received(self, data: bytes) -> None:
            super().data_received(data)
            if self._header_timer is None or self.transport.is_closing():
                return
            self._head_bytes += len(data)
            if self._head_bytes > max_header_bytes:  # still no end of the headers
                self._disarm()
                self.transport.write(_HEAD_TOO_LARGE)
                self.transport.close()

        def on_headers_complete(self) -> None:
            self._disarm()
            limit = self.limit_concurrency
            if limit is not None and self.parser.get_method() == b"POST" and _STOP_PATH.match(self.url or b""):
                self.limit_concurrency = None  # the stop is served whatever else is going on
            try:
                super().on_headers_complete()
            finally:
                self.limit_concurrency = limit

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing():
                self._arm()

        def handle_websocket_upgrade(self) -> None:
            self._forget()  # the connection is the WebSocket protocol's from now on
            super().handle_websocket_upgrade()

        def connection_lost(self, exc: Exception | None) -> None:
            self._forget()
            super().connection_lost(exc)

    return HeaderDeadlineProtocol


def uvicorn_options(*, header_timeout_s: float = HEADER_TIMEOUT_S) -> dict[str, Any]:
    """Keyword arguments of ``uvicorn.Config`` that bound what one client can hold."""
    options: dict[str, Any] = {
        "timeout_keep_alive": KEEP_ALIVE_S,
        "limit_concurrency": MAX_CONNECTIONS,
        "h11_max_incomplete_event_size": MAX_HEADER_BYTES,
        "ws_max_size": WS_MAX_MESSAGE_BYTES,
        # X-Forwarded-For is not trusted (uvicorn trusts it from 127.0.0.1 by default): a
        # local client could otherwise pick the address its wrong tokens are counted on.
        "proxy_headers": False,
    }
    protocol = guarded_http_protocol(header_timeout_s)
    if protocol is not None:
        options["http"] = protocol
    return options
