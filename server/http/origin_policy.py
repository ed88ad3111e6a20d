"""The Host and Origin rules of a server, as plain data (no web framework here).

See :mod:`server.http.host_origin` for what they refuse and why; the e-stop listener's
process applies the same rules.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Iterable
from dataclasses import dataclass
from urllib.parse import urlsplit

UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
"""Methods whose requests must come from an allowed origin when they carry one."""

_WILDCARDS = frozenset({"0.0.0.0", "::", ""})


def split_host(value: str) -> tuple[str, int | None] | None:
    """``(name, port)`` of a ``Host`` header (``name`` lower-case, IPv6 without brackets); None if malformed."""
    value = value.strip().lower()
    # ASCII only: "²".isdigit() is True, and int("²") raises.
    if not value or not value.isascii() or any(c in value for c in "/@?#\\ "):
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


def origin_malformed(origin: str | None) -> bool:
    """True when an ``Origin`` header is present but not ``scheme://host[:port]`` (or ``null``)."""
    if origin is None:
        return False
    value = origin.strip().rstrip("/").lower()
    if value == "null":
        return False
    if not value.isascii() or any(ord(c) < 0x21 for c in value):
        return True
    try:
        parts = urlsplit(value)
        _ = parts.port
    except ValueError:
        return True
    return not (parts.scheme and parts.hostname) or bool(parts.path or parts.query or parts.fragment)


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
        if not origin.isascii():
            return False
        try:  # urlsplit raises on "http://[x" (an unclosed IPv6 bracket), .port on a bad port
            parts = urlsplit(origin)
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
