"""Connection limits of the HTTP server: slow clients, idle connections, message sizes.

uvicorn closes a keep-alive connection that stays idle after a response, but a client
that sends its request headers one byte at a time (or opens a connection and sends
nothing) holds the connection for ever. :func:`guarded_http_protocol` returns uvicorn's
httptools protocol with a deadline on the request headers: a connection whose headers
are not complete ``header_timeout_s`` after it opened (or after its previous response)
is closed. The body's own deadline is :class:`server.limits.RequestGuard`'s.

:func:`uvicorn_options` gathers every limit for ``uvicorn.Config``.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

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


_HEAD_TOO_LARGE = (
    b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-type: application/json\r\n"
    b'content-length: 43\r\nconnection: close\r\n\r\n{"detail": "request headers are too large"}'
)


def guarded_http_protocol(
    header_timeout_s: float = HEADER_TIMEOUT_S, max_header_bytes: int = MAX_HEADER_BYTES
) -> type[asyncio.Protocol] | None:
    """uvicorn's httptools protocol with a deadline and a size limit on the request headers.

    Returns None when httptools is not installed (uvicorn then picks h11, whose head size
    limit is ``h11_max_incomplete_event_size``).
    """
    try:
        from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
    except ImportError:  # pragma: no cover - uvicorn[standard] brings httptools
        log.warning("httptools is not installed: no deadline on request headers")
        return None

    class HeaderDeadlineProtocol(HttpToolsProtocol):
        """Closes the connection when a request's headers take longer than the deadline."""

        _header_timer: asyncio.TimerHandle | None = None
        _head_bytes = 0

        def _arm(self) -> None:
            self._disarm()
            self._head_bytes = 0
            self._header_timer = self.loop.call_later(header_timeout_s, self._headers_late)

        def _disarm(self) -> None:
            if self._header_timer is not None:
                self._header_timer.cancel()
                self._header_timer = None

        def _headers_late(self) -> None:
            self._header_timer = None
            if not self.transport.is_closing():
                self.transport.close()

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._arm()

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
            super().on_headers_complete()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing():
                self._arm()

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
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
