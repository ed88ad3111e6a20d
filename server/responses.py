"""The error answers of each operation, as the OpenAPI document lists them, and the API's fallback.

Every error body is ``{"detail": ...}``: a text, or for 422 a list of items naming the
field (:class:`ValidationItem`). :func:`answers` builds the ``responses=`` mapping of an
operation from its status codes; routers add the ones every protected operation can
give (:data:`PROTECTED`).

:func:`api_fallback` answers what no API route does: a method an API path does not
have (405 with ``Allow``, e.g. ``OPTIONS``) and an API path that does not exist (404),
both in JSON, rather than the static page's mount.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from starlette.requests import Request
from starlette.routing import Match, Mount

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
