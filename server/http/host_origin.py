"""Host and Origin rules: what a browser on another site, or a rebinding DNS name, cannot do.

- **Host**: every HTTP request and WebSocket must name this server in its ``Host``
  header: ``localhost``, an IP address (v4 or v6; an IP cannot be rebound to another
  server), the bound host, or a name given with ``--allowed-host``. Anything else (a
  page of ``evil.example`` whose DNS name was rebound to 127.0.0.1) answers 400.
- **Origin**: a WebSocket handshake and every state-changing request (POST, PUT, PATCH,
  DELETE) that carries an ``Origin`` must come from this server's own page (the origin
  ``http://<its Host>``), or from an origin given with ``--cors-origin``. Scripts send no
  ``Origin`` and are not affected. A cross-site form or ``fetch`` answers 403; a
  cross-site WebSocket is refused at the handshake (403).

:class:`HostOriginPolicy` (:mod:`server.http.origin_policy`) holds the rules (the e-stop
listener uses them too);
:class:`HostOriginMiddleware` applies them to the app (pure ASGI, before routing).
"""

from __future__ import annotations

from starlette.datastructures import Headers
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

from server.http.origin_policy import UNSAFE_METHODS, HostOriginPolicy, origin_malformed, split_host

__all__ = ["UNSAFE_METHODS", "HostOriginMiddleware", "HostOriginPolicy", "split_host"]


class HostOriginMiddleware:
    """Refuse requests whose Host or Origin break the :class:`HostOriginPolicy` (pure ASGI)."""

    def __init__(self, app: ASGIApp, *, policy: HostOriginPolicy) -> None:
        self.app = app
        self.policy = policy

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        host = headers.get("host")
        problem: tuple[int, str] | None = None
        if not self.policy.host_allowed(host):
            problem = (400, "the Host header does not name this server")
        elif origin_malformed(headers.get("origin")):
            problem = (400, "the Origin header is malformed")
        elif (kind == "websocket" or scope["method"] in UNSAFE_METHODS) and not self.policy.origin_allowed(
            headers.get("origin"), host
        ):
            problem = (403, "requests from this origin are not allowed")
        if problem is None:
            await self.app(scope, receive, send)
            return
        status, detail = problem
        if kind == "websocket":  # closed before the handshake is accepted: HTTP 403
            await send({"type": "websocket.close", "code": 1008, "reason": detail})
            return
        await JSONResponse({"detail": detail}, status_code=status)(scope, receive, send)
