"""The viser port answers only the app's relay: a per-process key on every request.

viser binds 127.0.0.1, which every local user (and any page in a local browser, by
``fetch`` or WebSocket) can reach. :class:`ViewerGate` makes viser's own port refuse
every HTTP request and WebSocket handshake that does not carry the header
:data:`KEY_HEADER` with a random key made at start-up (``secrets.token_urlsafe``),
which only the relay (:mod:`server.routes.viser_relay`) knows and adds. A browser
cannot add that header to a WebSocket, and cannot add it to a cross-site ``fetch``
without a preflight that the gate refuses too. The token rules are the relay's.

viser 1.1 has no hook for this, so the gate is installed on the websockets server viser
runs (its ``process_request``, which websockets calls for every connection):

1. a connect callback on viser's transport closes, before anything is sent, every
   WebSocket that lacks the key (and hands the gate the websockets server object from
   the app's own first connection);
2. the app connects once with the key (the probe); the gate then wraps the server's
   ``process_request``: requests without the key answer 403 at the handshake;
3. viser's clients connected before that are disconnected.

A viser whose internals no longer fit raises :class:`ViewerGateError`; the viewer then
stops viser rather than serve it open.
"""

from __future__ import annotations

import hmac
import http
import logging
import secrets
import threading
from collections.abc import Callable, Mapping
from typing import Any

import viser
from websockets.sync.client import connect

log = logging.getLogger("orthosis.viewer")

KEY_HEADER = "X-Orthosis-Viewer-Key"
"""The header carrying the relay's key to viser's port."""

_REFUSED = "the 3D view is served through the orthosis app (/viser/)\n"


class ViewerGateError(RuntimeError):
    """The gate could not be installed on this viser server."""


class ViewerGate:
    """The key of this process and its check on viser's port.

    Concurrency: :meth:`install` from one thread; the checks run on viser's event loop.
    """

    def __init__(self) -> None:
        self.key = secrets.token_urlsafe(32)
        self.refused = 0
        self._server: Any = None
        self._captured = threading.Event()

    @property
    def headers(self) -> dict[str, str]:
        """The header the relay adds to every request to viser."""
        return {KEY_HEADER: self.key}

    def allows(self, headers: Mapping[str, str]) -> bool:
        """True when ``headers`` carry this process' key."""
        presented = headers.get(KEY_HEADER)
        return presented is not None and hmac.compare_digest(presented.encode(), self.key.encode())

    # ----- installation --------------------------------------------------------------

    def install(self, server: viser.ViserServer, port: int, timeout_s: float = 5.0) -> None:
        """Gate viser's port (see the module docstring).

        Raises:
            ViewerGateError: viser's transport does not look as expected, or the probe failed.
        """
        transport = getattr(server, "_websock_server", None)
        connections = getattr(transport, "_live_connections", None)
        if transport is None or not isinstance(connections, dict):
            raise ViewerGateError("this viser version has no transport the gate knows")
        transport.on_client_connect(self._on_connect_of(connections))
        try:
            with connect(
                f"ws://127.0.0.1:{port}",
                subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
                additional_headers=self.headers,
                open_timeout=timeout_s,
            ):
                if not self._captured.wait(timeout_s):
                    raise ViewerGateError("the probe connection did not reach the gate")
        except OSError as exc:
            raise ViewerGateError(f"cannot reach viser on port {port}: {exc}") from exc
        original = self._server.process_request
        self._server.process_request = self._gated(original)
        transport.disconnect_all_clients()  # anyone connected before the gate

    def _on_connect_of(self, connections: dict[Any, Any]) -> Callable[[Any], Any]:
        async def on_connect(client: Any) -> None:
            raw = connections.get(client.client_id)
            if raw is None:
                return
            if not self.allows(raw.request.headers):
                self.refused += 1
                await raw.close(1008, "viewer key required")
                return
            if not self._captured.is_set():
                self._server = raw.server
                self._captured.set()

        return on_connect

    def _gated(self, original: Callable[..., Any] | None) -> Callable[..., Any]:
        def process_request(connection: Any, request: Any) -> Any:
            if not self.allows(request.headers):
                self.refused += 1
                return connection.respond(http.HTTPStatus.FORBIDDEN, _REFUSED)
            return None if original is None else original(connection, request)

        return process_request
