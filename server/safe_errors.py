"""Error answers that stay small and JSON-safe, and the store's write failures as 507 / 503.

- **422**: pydantic's error items carry the refused ``input``; echoing it would send a
  10 MB body back, and a non-finite float in it cannot be encoded at all (a 500). The
  answer keeps ``loc``, ``msg`` and ``type`` of at most :data:`MAX_ERRORS` items, and
  ``input`` only when it is a short JSON scalar.
- **SQLite failures** that are about the file, not the request: a full disk (or a size
  limit) answers **507**, a read-only or locked file or an I/O error **503**; nothing was
  written (each write is one transaction). Other database errors stay a 500.
- Before a write: :func:`require_writable` (503 in read-only history mode) and, before
  a session start, :func:`require_room_to_record` (507 while the disk is full).
"""

from __future__ import annotations

import logging
import math
import sqlite3
from typing import Any

from fastapi import FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from sessions.errors import READ_ONLY_REFUSAL

log = logging.getLogger("orthosis.server")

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
    """The first :data:`MAX_ERRORS` error items, each ``loc``/``msg``/``type`` (+ small ``input``)."""
    out: list[dict[str, Any]] = []
    for error in list(errors)[:MAX_ERRORS]:
        loc = [p if isinstance(p, (int, str)) and not isinstance(p, bool) else str(p) for p in error.get("loc", ())]
        item: dict[str, Any] = {"type": str(error.get("type", "value_error")), "loc": loc, "msg": str(error.get("msg"))}
        echo, value = _safe_input(error.get("input"))
        if echo:
            item["input"] = value
        out.append(item)
    return out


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
