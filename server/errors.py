"""Error answers: 422 in FastAPI's format for domain checks, store errors, and the 500.

Domain validation (a trajectory leaving the subject's range of motion, a gain limit
with min > max, ...) happens after pydantic's checks, in the control_core dataclasses,
which raise :class:`~control_core.validation.ParameterError` naming the field. The
helpers here turn that into the same 422 body pydantic produces
(``{"detail": [{"loc": ["body", ...], "msg": ..., "type": ...}]}``), so a client needs
one error path.

No answer ever carries a traceback: unexpected exceptions answer 500 with a short
message and are logged on the server.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from control_core.validation import ParameterError
from sessions.clinic.connection import ClinicUnavailableError
from sessions.errors import (
    DuplicateSubjectError,
    InvalidValueError,
    NotFoundError,
    ReadOnlyStoreError,
    StoreError,
    SubjectHasSessionsError,
)

log = logging.getLogger("orthosis.server")


class ConflictError(Exception):
    """The request is valid but conflicts with the current state (answers 409)."""


class UnavailableError(Exception):
    """The server cannot do this now (read-only history mode...): answers 503."""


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
