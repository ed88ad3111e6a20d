"""Access token: one shared secret for the REST API, the WebSockets and the viser relay.

With a token configured, a request is let through when it carries the token in one of:

- ``Authorization: Bearer <token>`` (scripts);
- the HttpOnly cookie :data:`COOKIE_NAME`, set by ``POST /api/login`` (browsers, which
  cannot put a header on a WebSocket or an iframe);
- a ``?token=`` query parameter (scripts that cannot set headers).

The check runs before a WebSocket is accepted (a refused handshake answers 403).
Without a token configured (loopback only) everything is let through.

Not protected, on purpose: ``GET /api/health``, ``POST /api/login`` and the static
page (it holds no data and must load to ask for the token).
"""

from __future__ import annotations

from fastapi import HTTPException, WebSocketException, status
from starlette.requests import HTTPConnection

from server.http.ratelimit import FailedAuthLimiter
from server.http.tokens import COOKIE_NAME, token_matches

__all__ = ["COOKIE_NAME", "auth_limiter", "client_address", "require_token", "token_matches", "too_many"]


def presented_token(conn: HTTPConnection) -> str | None:
    """The token a request or WebSocket handshake carries, if any."""
    header = conn.headers.get("authorization", "")
    scheme, _, value = header.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    cookie = conn.cookies.get(COOKIE_NAME)
    if cookie:
        return cookie
    query = conn.query_params.get("token")
    return query or None


def too_many(wait_s: int) -> HTTPException:
    """The 429 answer: wait ``wait_s`` seconds."""
    return HTTPException(
        status_code=status.HTTP_429_TOO_MANY_REQUESTS,
        detail=f"too many wrong tokens from this address; try again in {wait_s} s",
        headers={"Retry-After": str(wait_s)},
    )


def connection_allowed(conn: HTTPConnection) -> bool:
    """True when the connection may use the protected API."""
    return token_matches(conn.app.state.settings.token, presented_token(conn))


def client_address(conn: HTTPConnection) -> str:
    """The client's address (the key of its failed-attempt bucket).

    The peer's address: uvicorn runs without proxy headers (``server.http.connections``), so
    an ``X-Forwarded-For`` a client sends cannot give it a bucket of its own.
    """
    return conn.client.host if conn.client is not None else "unknown"


def auth_limiter(conn: HTTPConnection) -> FailedAuthLimiter | None:
    """The app's limiter of wrong tokens (None when the app has none)."""
    return getattr(conn.app.state, "auth_limiter", None)


async def require_token(conn: HTTPConnection) -> None:
    """Dependency of every protected router.

    Raises:
        HTTPException: 401 for HTTP requests without the right token; 429 while the
            client must wait after too many wrong ones (:mod:`server.http.ratelimit`).
        WebSocketException: Policy violation (1008) for WebSockets without it; the
            handshake is refused before it is accepted.
    """
    settings = conn.app.state.settings
    if not settings.token:
        return
    presented = presented_token(conn)
    # The right token is compared first and never refused, whatever others guessed
    # from the same address (on loopback every local client shares 127.0.0.1).
    if token_matches(settings.token, presented):
        return
    limiter = auth_limiter(conn)
    if presented is not None and limiter is not None:
        wait_s = limiter.retry_after_s(client_address(conn))
        if wait_s:
            if conn.scope["type"] == "websocket":
                raise WebSocketException(code=status.WS_1008_POLICY_VIOLATION, reason="too many wrong tokens")
            raise too_many(wait_s)
        limiter.failed(client_address(conn))
    if conn.scope["type"] == "websocket":
        raise WebSocketException(code=status.WS_1008_POLICY_VIOLATION, reason="token required")
    raise HTTPException(
        status_code=status.HTTP_401_UNAUTHORIZED,
        detail="a valid token is required (Authorization: Bearer, the login cookie or ?token=)",
        headers={"WWW-Authenticate": "Bearer"},
    )
