"""Request limits, applied before the app parses anything (a pure ASGI middleware).

:class:`RequestGuard` reads each HTTP request body itself, then hands it to the app:

- **size**: a ``Content-Length`` above ``max_body_bytes`` answers 413 at once, without
  reading the body; a chunked body is counted as it arrives and answers 413 as soon as
  it passes the limit. The limit bounds the longest work a request can make the server
  do while holding the interpreter lock (parsing 64 KiB of JSON takes about 1 ms; 1 MB
  took 15-25 ms on the 2-vCPU target), which the e-stop listener's latency depends on.
- **time**: the whole body must arrive within ``body_timeout_s`` of the request's
  headers (408 otherwise). The time to send the headers is bounded by the HTTP
  protocol (:mod:`server.http.connections`).
- **strict JSON**: a JSON body must not carry ``NaN``, ``Infinity``, ``-Infinity``, a
  number that overflows a double (``1e400``) or an integer of 2^63 or more. Python's
  parser accepts all of them; the answer is a 422 naming the field
  (``loc`` = ``["body", ...path]``) instead of a 500 later on.

Answers are JSON (``{"detail": ...}``) and close the connection when the body was not
read to its end.
"""

from __future__ import annotations

import asyncio
import json
import re
from collections.abc import Callable
from typing import Any

from starlette.datastructures import Headers
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

DEFAULT_MAX_BODY_BYTES = 64 * 1024
"""Largest request body (the largest valid request is a few kB)."""

DEFAULT_BODY_TIMEOUT_S = 10.0
"""Longest time a client may take to send a request body."""

INT_LIMIT = 2**63
"""Integers of this magnitude or more are refused in any JSON body."""


class NonFiniteNumberError(ValueError):
    """A JSON number that is not a finite double, or an integer beyond 64 bits.

    Attributes:
        loc: Where it is: ``("body", key or index, ...)``.
        token: Its text in the request.
        reason: Why it is refused.
    """

    def __init__(self, loc: tuple[str | int, ...], token: str, reason: str) -> None:
        super().__init__(f"{'.'.join(map(str, loc))}: {reason}")
        self.loc = loc
        self.token = token
        self.reason = reason


class _Bad:
    """Stands in for a refused number while parsing; the walk then finds its path."""

    __slots__ = ("reason", "token")

    def __init__(self, token: str, reason: str) -> None:
        self.token = token[:40]
        self.reason = reason


def _constant(token: str) -> _Bad:
    return _Bad(token, "must be a finite number (NaN and Infinity are not JSON numbers)")


def _float(token: str) -> float | _Bad:
    value = float(token)
    if value in (float("inf"), float("-inf")):
        return _Bad(token, "must be a finite number (it overflows a 64-bit float)")
    if value == 0.0 and any(c in "123456789" for c in token.lower().partition("e")[0]):
        return _Bad(token, "must be a number a 64-bit float can hold (it underflows to 0)")
    return value


def _int(token: str) -> int | _Bad:
    digits = token.lstrip("-")
    if len(digits) > 19 or int(digits) >= INT_LIMIT:
        return _Bad(token, "must be an integer between -2^63 and 2^63 - 1")
    return int(token)


def _find_bad(value: Any, path: tuple[str | int, ...]) -> NonFiniteNumberError | None:
    stack: list[tuple[Any, tuple[str | int, ...]]] = [(value, path)]
    while stack:
        item, where = stack.pop()
        if isinstance(item, _Bad):
            return NonFiniteNumberError(where, item.token, item.reason)
        if isinstance(item, dict):
            stack.extend((v, (*where, k)) for k, v in reversed(item.items()))
        elif isinstance(item, list):
            stack.extend((v, (*where, i)) for i, v in reversed(list(enumerate(item))))
    return None


_SUSPECT = re.compile(rb"NaN|Infinity|\d{19}|[eE][+-]?0*\d{3}")
"""What a refused number needs in the text: the constants, 19 digits in a row, or an exponent of 100 or more."""


def strict_json_loads(data: bytes | str) -> Any:
    """Parse JSON, refusing non-finite numbers and integers beyond 64 bits.

    A body without anything :data:`_SUSPECT` (nearly all) is parsed by the C parser
    alone; the others with hooks on every number, which find the refused one.

    Raises:
        json.JSONDecodeError: Not JSON at all.
        NonFiniteNumberError: A refused number (its ``loc`` names where).
    """
    raw = data.encode() if isinstance(data, str) else data
    if _SUSPECT.search(raw) is None:
        return json.loads(raw)
    bad_seen: list[bool] = []

    def constant(token: str) -> _Bad:
        bad_seen.append(True)
        return _constant(token)

    def number(parse: Callable[[str], Any]) -> Callable[[str], Any]:
        def hook(token: str) -> Any:
            value = parse(token)
            if isinstance(value, _Bad):
                bad_seen.append(True)
            return value

        return hook

    value = json.loads(data, parse_constant=constant, parse_float=number(_float), parse_int=number(_int))
    if bad_seen:
        error = _find_bad(value, ("body",))
        if error is not None:
            raise error
    return value


def _is_json(headers: Headers) -> bool:
    kind = headers.get("content-type", "").split(";")[0].strip().lower()
    return kind == "application/json" or kind.endswith("+json")


class _TooLargeError(Exception):
    pass


class RequestGuard:
    """Body size, body time and strict JSON for every HTTP request (pure ASGI).

    Args:
        app: The app behind it.
        max_body_bytes: Largest body (413 above).
        body_timeout_s: Longest time to receive the body (408 after).
    """

    def __init__(
        self,
        app: ASGIApp,
        *,
        max_body_bytes: int = DEFAULT_MAX_BODY_BYTES,
        body_timeout_s: float = DEFAULT_BODY_TIMEOUT_S,
    ) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.body_timeout_s = body_timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        declared = headers.get("content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > self.max_body_bytes):
            await self._too_large(scope, receive, send)
            return
        try:
            body, more = await asyncio.wait_for(self._read(receive), self.body_timeout_s)
        except _TooLargeError:
            await self._too_large(scope, receive, send)
            return
        except TimeoutError:
            detail = f"the request body did not arrive within {self.body_timeout_s:g} s"
            await _answer(408, detail)(scope, receive, send)
            return
        if not more:
            return  # the client went away
        if body and _is_json(headers):
            try:
                strict_json_loads(body)
            except NonFiniteNumberError as exc:
                item = {"type": "finite_number", "loc": list(exc.loc), "msg": exc.reason, "input": exc.token}
                await JSONResponse({"detail": [item]}, status_code=422)(scope, receive, send)
                return
            except (ValueError, UnicodeDecodeError):
                pass  # not JSON: the app answers its own 422
        await self.app(scope, _replay(body, receive), send)

    async def _read(self, receive: Receive) -> tuple[bytes, bool]:
        """The whole body; False when the client disconnected instead."""
        parts: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return b"", False
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_body_bytes:
                raise _TooLargeError
            parts.append(chunk)
            if not message.get("more_body", False):
                return b"".join(parts), True

    async def _too_large(self, scope: Scope, receive: Receive, send: Send) -> None:
        detail = f"request body larger than {self.max_body_bytes} bytes"
        await _answer(413, detail)(scope, receive, send)


def _answer(status: int, detail: str) -> JSONResponse:
    # The rest of the body is not read: the connection cannot carry another request.
    return JSONResponse({"detail": detail}, status_code=status, headers={"Connection": "close"})


def _replay(body: bytes, receive: Receive) -> Receive:
    """A ``receive`` that gives the body read already, then what the client sends next."""
    sent = False

    async def replay() -> Message:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return replay
