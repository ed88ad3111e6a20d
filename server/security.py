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

:class:`HostOriginPolicy` holds the rules (the e-stop listener uses them too);
:class:`HostOriginMiddleware` applies them to the app (pure ASGI, before routing).
"""

from __future__ import annotations

import ipaddress
from collections.abc import Iterable
from dataclasses import dataclass
from urllib.parse import urlsplit

from starlette.datastructures import Headers
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
"""Methods whose requests must come from an allowed origin when they carry one."""

_WILDCARDS = frozenset({"0.0.0.0", "::", ""})


def split_host(value: str) -> tuple[str, int | None] | None:
    """``(name, port)`` of a ``Host`` header (``name`` lower-case, IPv6 without brackets); None if malformed."""
    value = value.strip().lower()
    if not value or any(c in value for c in "/@?#\\ "):
        return None
    if value.startswith("["):
        end = value.find("]")
        if end < 0:
            return None
        name, rest = value[1:end], value[end + 1 :]
        if rest and not rest.startswith(":"):
            return None
        port_text = rest[1:] if rest else ""
    else:
        name, _, port_text = value.partition(":")
    if port_text and not (port_text.isdigit() and 0 < int(port_text) < 65536):
        return None
    return name.rstrip("."), int(port_text) if port_text else None


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class HostOriginPolicy:
    """The Host and Origin rules of one server.

    Attributes:
        names: Host names accepted besides ``localhost`` and IP addresses (lower-case).
        cors_origins: Origins accepted besides the server's own (``scheme://host[:port]``).
        own_ports: Ports whose page counts as the server's own origin (the HTTP port;
            the e-stop listener accepts requests from the HTTP port's page).
    """

    names: frozenset[str]
    cors_origins: frozenset[str]
    own_ports: frozenset[int]

    @classmethod
    def build(
        cls, bound_host: str, port: int, allowed_hosts: Iterable[str] = (), cors_origins: Iterable[str] = ()
    ) -> HostOriginPolicy:
        """The policy of a server bound to ``bound_host:port``."""
        names = {"localhost", *(h.strip().lower().rstrip(".") for h in allowed_hosts if h.strip())}
        if bound_host not in _WILDCARDS:
            names.add(bound_host.lower().strip("[]"))
        origins = frozenset(o.strip().rstrip("/").lower() for o in cors_origins if o.strip())
        return cls(frozenset(names), origins, frozenset({port}))

    def host_allowed(self, host_header: str | None) -> bool:
        """True when ``Host`` names this server (see the module docstring)."""
        if host_header is None:
            return False
        parsed = split_host(host_header)
        if parsed is None:
            return False
        name = parsed[0]
        return name in self.names or _is_ip(name)

    def origin_allowed(self, origin: str | None, host_header: str | None) -> bool:
        """True when a request with this ``Origin`` may change state (no Origin: a script, allowed).

        Allowed: the request's own origin, a ``--cors-origin``, and the page of one of
        :attr:`own_ports` under an accepted name, a loopback address or the request's host.
        """
        if origin is None:
            return True
        origin = origin.strip().rstrip("/").lower()
        if origin in self.cors_origins:
            return True
        parts = urlsplit(origin)
        try:
            origin_port = parts.port or (443 if parts.scheme == "https" else 80)
        except ValueError:
            return False
        name = (parts.hostname or "").rstrip(".")
        if parts.scheme not in ("http", "https") or not name or parts.path or parts.query:
            return False
        request = split_host(host_header or "")
        if request is not None and name == request[0]:
            if origin_port == (request[1] or (443 if parts.scheme == "https" else 80)):
                return True  # same origin
            if origin_port in self.own_ports:
                return True  # the HTTP port's page, seen from the e-stop listener
        return origin_port in self.own_ports and (name in self.names or _is_loopback(name))


def _is_loopback(name: str) -> bool:
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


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
