"""The e-stop on a port of its own, answered by a listener that parses nothing else.

``POST /api/estop`` on the app waits behind whatever uvicorn's event loop is doing
(parsing other requests, encoding answers). :class:`EstopListener` answers the same
request on a second port (``--estop-port``, default the HTTP port + 1) from a thread
of its own: a ``selectors`` loop that reads at most :data:`MAX_HEAD_BYTES` of request
head per connection, checks the app's Host, Origin and token rules, and calls its
target's ``estop()`` before writing its answer. The server runs it in a process of its
own (:mod:`server.estop.process`), whose target presses the shared e-stop line, so it
never waits for the server's interpreter lock; ``benchmarks/estop_load.py`` measures it.

The answer is the app's (202 ``{"id", "state", "accepted_wall_time"}``), with CORS
headers for the app's own page, whose origin is the HTTP port's. Every connection
carries one request (``Connection: close``); a connection that has not sent its head
within ``request_timeout_s`` is closed, and when :data:`MAX_PENDING` connections are
pending the oldest is dropped, so idle clients cannot keep the e-stop out.

Concurrency: :meth:`EstopListener.start` and :meth:`EstopListener.stop` from the
owner's thread; requests are handled on the listener's thread.
"""

from __future__ import annotations

import contextlib
import json
import logging
import selectors
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol
from urllib.parse import parse_qs, urlsplit

from server.http.origin_policy import HostOriginPolicy, origin_malformed
from server.http.ratelimit import FailedAuthLimiter
from server.http.tokens import COOKIE_NAME, token_matches

log = logging.getLogger("orthosis.server")

MAX_HEAD_BYTES = 8192
"""Largest request head (request line and headers) the listener reads."""

MAX_PENDING = 64
"""Connections waiting for their request at once (the oldest is dropped beyond)."""

PATH = "/api/estop"

TURN_S = 0.1
"""Longest wait of one turn of the listener's loop (its heartbeat's period at most)."""

REASON = "e-stop (operator, e-stop port)"
"""The reason recorded for a stop from this listener (the app's route records "e-stop (operator)")."""


class EstopTarget(Protocol):
    """What the listener stops: the control service."""

    def estop(self, reason: str = ...) -> int | None: ...

    def state(self) -> str: ...


@dataclass(frozen=True)
class ParsedRequest:
    """The parts of a request head the listener looks at."""

    method: str
    path: str
    query: dict[str, list[str]]
    headers: dict[str, str]

    def token(self) -> str | None:
        """The token it carries (Bearer header, login cookie or ``?token=``), if any."""
        scheme, _, value = self.headers.get("authorization", "").partition(" ")
        if scheme.lower() == "bearer" and value.strip():
            return value.strip()
        for part in self.headers.get("cookie", "").split(";"):
            name, _, value = part.strip().partition("=")
            if name == COOKIE_NAME and value:
                return value
        values = self.query.get("token")
        return values[0] if values else None


def parse_head(head: bytes) -> ParsedRequest | None:
    """The request line and headers of ``head`` (up to the blank line); None when malformed.

    Never raises: any head that cannot be read as HTTP/1.x (a target ``urlsplit``
    refuses, such as ``//[x``, a control character, a header without a name) is None.
    """
    try:
        return _parse_head(head)
    except ValueError:
        return None


def _parse_head(head: bytes) -> ParsedRequest | None:
    text = head.decode("latin-1")
    lines = text.split("\r\n")
    parts = lines[0].split(" ")
    if len(parts) != 3 or not parts[2].startswith("HTTP/1."):
        return None
    headers: dict[str, str] = {}
    for line in lines[1:]:
        if not line:
            continue
        name, sep, value = line.partition(":")
        if not sep or not name or name != name.strip():
            return None
        headers[name.lower()] = value.strip()
    if any(ord(c) < 0x21 or ord(c) > 0x7E for c in parts[0] + parts[1]):
        return None
    target = urlsplit(parts[1])
    return ParsedRequest(parts[0].upper(), target.path, parse_qs(target.query), headers)


@dataclass
class _Pending:
    sock: socket.socket
    address: str
    deadline_s: float
    buffer: bytearray = field(default_factory=bytearray)


def _response(status: int, reason: str, body: dict[str, Any] | None, headers: dict[str, str]) -> bytes:
    payload = b"" if body is None else json.dumps(body, separators=(",", ":")).encode()
    lines = [f"HTTP/1.1 {status} {reason}", "Connection: close", f"Content-Length: {len(payload)}"]
    if body is not None:
        lines.append("Content-Type: application/json")
    lines += [f"{k}: {v}" for k, v in headers.items()]
    return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1") + payload


_REASONS = {202: "Accepted", 204: "No Content", 400: "Bad Request", 401: "Unauthorized", 403: "Forbidden"}
_REASONS.update({404: "Not Found", 405: "Method Not Allowed", 429: "Too Many Requests", 431: "Too Large"})


class EstopListener:
    """An HTTP listener that answers ``POST /api/estop`` and nothing else.

    Args:
        target: What to stop (``estop()`` and ``state()``).
        host: Address to bind (the app's).
        port: Port to bind (0: any free port; :attr:`port` tells which).
        policy: The app's Host and Origin rules.
        token: The app's token (None: none required).
        limiter: Back-off on wrong tokens (shared with the app), or None.
        request_timeout_s: Longest time a connection may take to send its request head.
        clock: Wall clock stamped into ``accepted_wall_time``.
        heartbeat: Called at every turn of the listener's loop (at least every
            :data:`TURN_S`): how a supervisor knows it is not hung.

    No input ends the loop: a request that cannot be parsed or checked gets a 400 and
    its connection is closed; a failure in one turn is logged and the next turn runs.
    """

    def __init__(
        self,
        target: EstopTarget,
        *,
        host: str,
        port: int,
        policy: HostOriginPolicy,
        token: str | None,
        limiter: FailedAuthLimiter | None = None,
        request_timeout_s: float = 2.0,
        clock: Callable[[], float] = time.time,
        heartbeat: Callable[[], None] | None = None,
    ) -> None:
        self.target = target
        self.host = host
        self.requested_port = port
        self.port: int | None = None
        self.policy = policy
        self.token = token
        self.limiter = limiter
        self.request_timeout_s = request_timeout_s
        self._clock = clock
        self._heartbeat = heartbeat
        self.accepted = 0
        self.failures = 0
        """Turns or requests that raised (each logged; the loop went on)."""
        self.refused = 0
        self._sock: socket.socket | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()

    def start(self) -> int:
        """Bind, listen and start the thread; returns the bound port.

        Raises:
            OSError: The port cannot be bound.
        """
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if hasattr(socket, "TCP_DEFER_ACCEPT"):  # accept once the request has arrived
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_DEFER_ACCEPT, 1)
            sock.bind((self.host, self.requested_port))
            sock.listen(128)
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        self._sock = sock
        self.port = int(sock.getsockname()[1])
        self._thread = threading.Thread(target=self._run, name="estop-listener", daemon=True)
        self._thread.start()
        return self.port

    def stop(self) -> None:
        """Stop the thread and close the port (safe to call twice)."""
        self._stopping.set()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for s in (self._sock, self._wake_r, self._wake_w):
            if s is not None:
                s.close()
        self._sock = None

    # ----- the thread ----------------------------------------------------------------

    def _run(self) -> None:
        assert self._sock is not None
        selector = selectors.DefaultSelector()
        selector.register(self._sock, selectors.EVENT_READ, None)
        selector.register(self._wake_r, selectors.EVENT_READ, None)
        pending: dict[int, _Pending] = {}
        try:
            while not self._stopping.is_set():
                try:
                    self._turn(selector, pending)
                except Exception:  # one bad turn must not end the listener
                    self.failures += 1
                    log.exception("e-stop listener: a turn failed; going on")
                    time.sleep(0.01)  # a failure that repeats must not spin the CPU
        finally:
            for item in list(pending.values()):
                self._close(selector, pending, item)
            selector.close()

    def _turn(self, selector: selectors.BaseSelector, pending: dict[int, _Pending]) -> None:
        if self._heartbeat is not None:
            self._heartbeat()
        for key, _ in selector.select(timeout=TURN_S):
            if key.fileobj is self._sock:
                self._accept(selector, pending)
            elif key.fileobj is not self._wake_r:
                self._readable(selector, pending, key.data)
        self._expire(selector, pending)

    def _accept(self, selector: selectors.BaseSelector, pending: dict[int, _Pending]) -> None:
        assert self._sock is not None
        while True:
            try:
                conn, address = self._sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                log.warning("e-stop listener: accept failed: %s", exc)
                return
            conn.setblocking(False)
            if len(pending) >= MAX_PENDING:
                oldest = min(pending.values(), key=lambda p: p.deadline_s)
                self._close(selector, pending, oldest)
            item = _Pending(conn, str(address[0]), time.monotonic() + self.request_timeout_s)
            pending[conn.fileno()] = item
            selector.register(conn, selectors.EVENT_READ, item)
            # The request is usually there already: answer it without another select.
            self._readable(selector, pending, item)

    def _readable(self, selector: selectors.BaseSelector, pending: dict[int, _Pending], item: _Pending) -> None:
        try:
            data = item.sock.recv(4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._close(selector, pending, item)
            return
        item.buffer += data
        end = item.buffer.find(b"\r\n\r\n")
        if end < 0:
            if len(item.buffer) > MAX_HEAD_BYTES:
                self._reply(selector, pending, item, 431, {"detail": "request head too large"})
            return
        self._reply(selector, pending, item, *self.answer(bytes(item.buffer[:end]), item.address))

    def _expire(self, selector: selectors.BaseSelector, pending: dict[int, _Pending]) -> None:
        now = time.monotonic()
        for item in [p for p in pending.values() if p.deadline_s < now]:
            self._close(selector, pending, item)

    def _reply(
        self,
        selector: selectors.BaseSelector,
        pending: dict[int, _Pending],
        item: _Pending,
        status: int,
        body: dict[str, Any] | None,
        headers: dict[str, str] | None = None,
    ) -> None:
        with contextlib.suppress(OSError):
            item.sock.send(_response(status, _REASONS.get(status, "Error"), body, headers or {}))
        self._close(selector, pending, item)

    @staticmethod
    def _close(selector: selectors.BaseSelector, pending: dict[int, _Pending], item: _Pending) -> None:
        pending.pop(item.sock.fileno(), None)
        with contextlib.suppress(KeyError, ValueError):
            selector.unregister(item.sock)
        item.sock.close()

    # ----- one request ---------------------------------------------------------------

    def answer(self, head: bytes, client: str) -> tuple[int, dict[str, Any] | None, dict[str, str]]:
        """The answer to one request head (without its blank line); never raises.

        A head that cannot be parsed, or whose checks fail on it, is a 400.
        """
        try:
            request = parse_head(head)
            if request is not None:
                return self.handle(request, client)
        except Exception:  # a check that could not read the request: refuse it, go on
            self.failures += 1
            log.exception("e-stop listener: a request could not be checked")
        return self._refuse(400, "malformed request")

    def handle(self, request: ParsedRequest, client: str) -> tuple[int, dict[str, Any] | None, dict[str, str]]:
        """The answer to one request: status, JSON body (or None) and extra headers."""
        host = request.headers.get("host")
        origin = request.headers.get("origin")
        if not self.policy.host_allowed(host):
            return self._refuse(400, "the Host header does not name this server")
        if origin_malformed(origin):
            return self._refuse(400, "the Origin header is malformed")
        cors = self._cors(origin, host)
        if request.path != PATH:
            return self._refuse(404, f"only POST {PATH} is served on this port", cors)
        if request.method == "OPTIONS":
            return 204, None, {**cors, "Access-Control-Allow-Methods": "POST", "Access-Control-Max-Age": "600"}
        if request.method != "POST":
            return self._refuse(405, f"{PATH} takes POST", {**cors, "Allow": "POST, OPTIONS"})
        if not self.policy.origin_allowed(origin, host):
            return self._refuse(403, "requests from this origin are not allowed")
        if self.token:
            presented = request.token()
            if not token_matches(self.token, presented):
                return self._wrong_token(presented is not None, client, cors)
        accepted_wall_time = self._clock()
        session_id = self.target.estop(REASON)
        self.accepted += 1
        answer = {"id": session_id, "state": self.target.state(), "accepted_wall_time": accepted_wall_time}
        return 202, answer, cors

    def _wrong_token(
        self, presented: bool, client: str, cors: dict[str, str]
    ) -> tuple[int, dict[str, Any], dict[str, str]]:
        """401, or 429 while the client must wait after too many wrong tokens.

        Called only for a wrong or missing token: the right token is compared first and
        always stops, whatever others guessed from the same address.
        """
        if presented and self.limiter is not None:
            wait_s = self.limiter.retry_after_s(client)
            if wait_s:
                return self._refuse(
                    429, f"too many wrong tokens; try again in {wait_s} s", {"Retry-After": str(wait_s)}
                )
            self.limiter.failed(client)
        return self._refuse(401, "a valid token is required", {**cors, "WWW-Authenticate": "Bearer"})

    def _refuse(
        self, status: int, detail: str, headers: dict[str, str] | None = None
    ) -> tuple[int, dict[str, Any], dict[str, str]]:
        self.refused += 1
        return status, {"detail": detail}, headers or {}

    def _cors(self, origin: str | None, host: str | None) -> dict[str, str]:
        """CORS headers letting the app's own page read the answer (none for other origins)."""
        if origin is None or not self.policy.origin_allowed(origin, host):
            return {}
        return {
            "Access-Control-Allow-Origin": origin,
            "Access-Control-Allow-Credentials": "true",
            "Access-Control-Allow-Headers": "Authorization, Content-Type",
            "Vary": "Origin",
        }
