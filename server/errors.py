"""Every error answer of the API, in one place.

Domain checks and store errors:

- Domain validation (a trajectory leaving the subject's range of motion, a gain limit
  with min > max, ...) happens after pydantic's checks, in the control_core
  dataclasses, which raise :class:`~control_core.validation.ParameterError` naming the
  field. The helpers here turn that into the same 422 body pydantic produces
  (``{"detail": [{"loc": ["body", ...], "msg": ..., "type": ...}]}``), so a client
  needs one error path.
- No answer ever carries a traceback: unexpected exceptions answer 500 with a short
  message and are logged on the server.

Small, JSON-safe answers:

- **422**: pydantic's error items carry the refused ``input``; echoing it would send a
  10 MB body back, and a non-finite float in it cannot be encoded at all (a 500). The
  answer keeps ``loc``, ``msg`` and ``type`` of at most :data:`MAX_ERRORS` items, and
  ``input`` only when it is a short JSON scalar.
- **SQLite failures** that are about the file, not the request: a full disk (or a size
  limit) answers **507**, a read-only or locked file or an I/O error **503**; nothing was
  written (each write is one transaction). Other database errors stay a 500.
- Before a write: :func:`require_writable` (503 in read-only history mode) and, before
  a session start, :func:`require_room_to_record` (507 while the disk is full).

What the OpenAPI document lists:

- Every error body is ``{"detail": ...}``: a text, or for 422 a list of items naming
  the field (:class:`ValidationItem`). :func:`answers` builds the ``responses=``
  mapping of an operation from its status codes; routers add the ones every protected
  operation can give (:data:`PROTECTED`).
- :func:`api_fallback` answers what no API route does: a method an API path does not
  have (405 with ``Allow``, e.g. ``OPTIONS``) and an API path that does not exist
  (404), both in JSON, rather than the static page's mount.
"""

from __future__ import annotations

import logging
import math
import sqlite3
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from fastapi import FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from starlette.routing import Match, Mount
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from control_core.validation import ParameterError
from sessions.clinic.connection import ClinicUnavailableError
from sessions.errors import (
    READ_ONLY_REFUSAL,
    DuplicateSubjectError,
    InvalidValueError,
    NotFoundError,
    ReadOnlyStoreError,
    StoreError,
    SubjectHasSessionsError,
)
from sessions.errors import ConflictError as ConflictError  # 409, raised by routes as the domain does
from sessions.errors import UnavailableError as UnavailableError  # 503

log = logging.getLogger("orthosis.server")


class BusyError(Exception):
    """Too much of this kind of work is queued: answers 429 with ``Retry-After``.

    Args:
        detail: What is busy, in words.
        retry_after_s: Whole seconds after which a retry may be taken.
    """

    def __init__(self, detail: str, retry_after_s: int = 2) -> None:
        super().__init__(detail)
        self.retry_after_s = retry_after_s


def field_error(
    loc: Sequence[str | int], msg: str, value: Any = None, kind: str = "value_error"
) -> RequestValidationError:
    """A 422 naming ``loc`` (e.g. ``("body", "trajectory", "amplitude_rad")``) and the reason."""
    return RequestValidationError([{"type": kind, "loc": tuple(loc), "msg": msg, "input": value}])


def parameter_loc(prefix: Sequence[str], err: ParameterError) -> tuple[str, ...]:
    """The ``loc`` of a ParameterError raised while checking the part at ``prefix``."""
    parts = [p for p in err.field.split(".") if p]
    # Fields already named with their part ("adaptation.kp") must not repeat it.
    if prefix and parts and parts[0] == prefix[-1]:
        parts = parts[1:]
    return (*prefix, *parts)


@contextmanager
def domain_errors(*prefix: str) -> Iterator[None]:
    """Turn a ParameterError raised inside the block into a 422 at ``prefix`` + its field.

    Args:
        prefix: Where the checked part sits, e.g. ``("body", "controller")``.
    """
    try:
        yield
    except ParameterError as exc:
        raise field_error(parameter_loc(prefix, exc), exc.reason) from None


def _json(status: int, detail: Any) -> JSONResponse:
    return JSONResponse(status_code=status, content={"detail": detail})


async def _not_found(_: Request, exc: Exception) -> JSONResponse:
    return _json(404, str(exc))


async def _conflict(_: Request, exc: Exception) -> JSONResponse:
    return _json(409, str(exc))


async def _unavailable(_: Request, exc: Exception) -> JSONResponse:
    return _json(503, str(exc))


async def _busy(_: Request, exc: Exception) -> JSONResponse:
    wait_s = exc.retry_after_s if isinstance(exc, BusyError) else 2
    return JSONResponse(status_code=429, content={"detail": str(exc)}, headers={"Retry-After": str(wait_s)})


async def _invalid_value(_: Request, exc: Exception) -> JSONResponse:
    return _json(422, [{"type": "value_error", "loc": ["body"], "msg": str(exc), "input": None}])


async def _store_error(request: Request, exc: Exception) -> JSONResponse:
    log.error("store error on %s %s: %s", request.method, request.url.path, exc)
    return _json(500, "database error")


class CatchAllMiddleware:
    """Answer an unexpected exception with a short 500 and log it (pure ASGI middleware).

    Starlette's own last-resort handler re-raises after answering, which makes uvicorn
    drop the keep-alive connection; this one answers and keeps the connection usable.
    When the response had already started, the exception is re-raised (nothing else
    can be sent).
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracked(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracked)
        except Exception:
            log.exception("unexpected error on %s %s", scope.get("method"), scope.get("path"))
            if started:
                raise
            await _json(500, "internal server error")(scope, receive, send)


def install_error_handlers(app: FastAPI) -> None:
    """Map store errors to 404 / 409 / 422 and anything unexpected to a short 500."""
    app.add_middleware(CatchAllMiddleware)
    app.add_exception_handler(NotFoundError, _not_found)
    app.add_exception_handler(DuplicateSubjectError, _conflict)
    app.add_exception_handler(SubjectHasSessionsError, _conflict)
    app.add_exception_handler(ConflictError, _conflict)
    app.add_exception_handler(UnavailableError, _unavailable)
    app.add_exception_handler(BusyError, _busy)
    app.add_exception_handler(ReadOnlyStoreError, _unavailable)
    app.add_exception_handler(ClinicUnavailableError, _unavailable)
    app.add_exception_handler(InvalidValueError, _invalid_value)
    app.add_exception_handler(StoreError, _store_error)


# -- small, JSON-safe answers; the store's write failures ---------------------------

MAX_ERRORS = 20
"""Validation error items in one answer."""

MAX_INPUT_CHARS = 200
"""Longest string ``input`` echoed in a validation error item."""

_FULL = 13  # SQLITE_FULL
_UNAVAILABLE = {3: "permission denied", 5: "busy", 6: "locked", 8: "read-only", 10: "I/O error", 14: "cannot open"}


def _safe_input(value: Any) -> tuple[bool, Any]:
    """Whether to echo ``value``, and its JSON-safe form."""
    if value is None or isinstance(value, bool):
        return True, value
    if isinstance(value, int):
        return abs(value) < 2**63, value
    if isinstance(value, float):
        return math.isfinite(value), value
    if isinstance(value, str):
        return True, value if len(value) <= MAX_INPUT_CHARS else value[:MAX_INPUT_CHARS] + "..."
    return False, None


def safe_error_items(errors: Any) -> list[dict[str, Any]]:
    """The first :data:`MAX_ERRORS` error items: ``loc``, ``msg``, ``type``, a small ``input``, a number's bounds."""
    out: list[dict[str, Any]] = []
    for error in list(errors)[:MAX_ERRORS]:
        loc = [p if isinstance(p, (int, str)) and not isinstance(p, bool) else str(p) for p in error.get("loc", ())]
        item: dict[str, Any] = {"type": str(error.get("type", "value_error")), "loc": loc, "msg": str(error.get("msg"))}
        echo, value = _safe_input(error.get("input"))
        if echo:
            item["input"] = value
        bounds = _bounds(error.get("ctx"))
        if bounds:
            item["ctx"] = bounds
        out.append(item)
    return out


def _bounds(ctx: Any) -> dict[str, float]:
    """A refused number's bounds (``ge``, ``gt``, ``le``, ``lt``), for a page that shows them in the field's unit."""
    if not isinstance(ctx, dict):
        return {}
    return {
        k: float(v)
        for k, v in ctx.items()
        if k in ("ge", "gt", "le", "lt") and isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    }


async def validation_error(_: Request, exc: Exception) -> JSONResponse:
    """422 with the error items made small and JSON-safe."""
    assert isinstance(exc, RequestValidationError)
    return JSONResponse(status_code=422, content={"detail": safe_error_items(exc.errors())})


def store_failure(exc: sqlite3.Error) -> tuple[int, str] | None:
    """``(status, detail)`` of a database error about the file itself; None for other errors."""
    code = getattr(exc, "sqlite_errorcode", None)
    if code is None:
        text = str(exc).lower()
        if "database or disk is full" in text:
            code = _FULL
        elif "readonly" in text or "read-only" in text:
            code = 8
        else:
            return None
    primary = int(code) & 0xFF
    if primary == _FULL:
        return 507, "the database cannot grow: its disk is full (nothing was written; free space and retry)"
    if primary in _UNAVAILABLE:
        return 503, f"the database cannot be written now ({_UNAVAILABLE[primary]}; nothing was written)"
    return None


async def database_error(request: Request, exc: Exception) -> JSONResponse:
    """507 / 503 for a full, read-only or unavailable database; else the short 500."""
    assert isinstance(exc, sqlite3.Error)
    answer = store_failure(exc)
    if answer is None:
        log.error("database error on %s %s: %s", request.method, request.url.path, exc)
        return JSONResponse(status_code=500, content={"detail": "database error"})
    status, detail = answer
    log.warning("%s %s answered %d: %s", request.method, request.url.path, status, exc)
    headers = {"Retry-After": "5"} if status == 503 else None
    return JSONResponse(status_code=status, content={"detail": detail}, headers=headers)


def install_safe_error_handlers(app: FastAPI) -> None:
    """Register the small 422 and the 507 / 503 of database failures."""
    app.add_exception_handler(RequestValidationError, validation_error)
    app.add_exception_handler(sqlite3.Error, database_error)


async def require_writable(request: Request) -> None:
    """Dependency of the routes that write: 503 while the server shows the history only.

    Raises:
        HTTPException: 503 in read-only history mode (``Settings.read_only``).
    """
    if getattr(request.app.state.settings, "read_only", False):
        raise HTTPException(status_code=503, detail=READ_ONLY_REFUSAL)


async def require_room_to_record(request: Request) -> None:
    """Dependency of a session start: 507 while the database's disk cannot take a session.

    Raises:
        HTTPException: 503 in read-only mode; 507 when the disk is full (see
            :mod:`sessions.storage.reserve`).
    """
    await require_writable(request)
    recording = request.app.state.roles.sessions
    problem = recording.write_problem() if recording is not None else None
    if problem is not None:
        raise HTTPException(status_code=507, detail=f"cannot start a session: {problem}")


# -- the answers each operation lists, and the API's fallback ---------------------------

_DESCRIPTIONS = {
    400: "The Host or Origin header is malformed, or Host does not name this server",
    401: "A valid token is required",
    403: "A request from another site (Origin) may not change anything here",
    404: "No such subject, session or path",
    408: "The request body took too long to arrive",
    409: "Conflicts with the current state (a session runs, a code is taken, ...)",
    413: "The request body is larger than the limit",
    422: "A field is refused; loc names it",
    429: "Too many wrong tokens from this address, or too much of this work queued; see Retry-After",
    503: "The database cannot be written now (read-only history mode, locked, I/O error)",
    507: "The database's disk is full; nothing was written",
}


class ValidationItem(BaseModel):
    """One refused field."""

    type: str
    loc: list[str | int]
    msg: str
    input: Any = None
    ctx: dict[str, float] | None = None
    """A refused number's bounds in SI units (``ge``, ``gt``, ``le``, ``lt``)."""


class ErrorOut(BaseModel):
    """An error answer: a text, or the refused fields (422)."""

    detail: str | list[ValidationItem]


def answers(*codes: int) -> dict[int | str, dict[str, Any]]:
    """The ``responses=`` mapping of the error status ``codes``."""
    return {code: {"model": ErrorOut, "description": _DESCRIPTIONS[code]} for code in sorted(set(codes))}


PROTECTED = answers(400, 401, 429)
"""Answers every operation behind the token can give."""

OPEN = answers(400)
"""Answers every open operation can give."""

WRITE = (403, 408, 413, 422)
"""Codes of every state-changing operation (Origin, body time and size, validation)."""


_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS", "TRACE")


def _allowed_methods(request: Request) -> list[str]:
    """The methods some API route serves at this path (Starlette's own matching)."""
    allowed = []
    for method in _METHODS:
        scope = {**request.scope, "method": method}
        for route in request.app.router.routes:
            if isinstance(route, Mount) or getattr(route, "endpoint", None) is api_fallback:
                continue
            match, _ = route.matches(scope)
            if match is Match.FULL:
                allowed.append(method)
                break
    return allowed


async def api_fallback(request: Request) -> JSONResponse:
    """405 (with ``Allow``) for a method the path lacks, 404 for an unknown API path."""
    allowed = _allowed_methods(request)
    if allowed:
        return JSONResponse(
            {"detail": f"method {request.method} not allowed; allowed: {', '.join(allowed)}"},
            status_code=405,
            headers={"Allow": ", ".join(allowed)},
        )
    return JSONResponse({"detail": f"no API path {request.url.path}"}, status_code=404)


def install_api_fallback(app: FastAPI) -> None:
    """Answer unknown API paths and methods in JSON (add after the API routers, before the page)."""
    app.add_api_route("/api/{rest:path}", api_fallback, methods=list(_METHODS), include_in_schema=False)
