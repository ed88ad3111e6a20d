"""What every request passes before the routes: Host/Origin, body limits, strict JSON.

:func:`harden` wires the pieces into an app (see each module):

- :class:`~server.http.host_origin.HostOriginMiddleware` (outermost): Host and Origin rules;
- :class:`~server.http.request_limits.RequestGuard`: body size and time, strict JSON;
- the small, JSON-safe 422 and the 507 / 503 of database failures
  (:mod:`server.errors`);
- the back-off on wrong tokens (:class:`~server.http.ratelimit.FailedAuthLimiter`, on
  ``app.state.auth_limiter``);
- the JSON fallback of unknown API paths and methods (:mod:`server.errors`).

:func:`start_estop_listener` starts the e-stop listener's process of an app's settings
(:mod:`server.estop.process`).
"""

from __future__ import annotations

import asyncio

import anyio.to_thread
from fastapi import FastAPI

from control_core.runtime.commands import EstopLine
from server.errors import install_api_fallback, install_safe_error_handlers
from server.estop.process import EstopProcess
from server.http.host_origin import HostOriginMiddleware, HostOriginPolicy
from server.http.ratelimit import FailedAuthLimiter
from server.http.request_limits import RequestGuard
from server.settings import Settings


def policy_of(settings: Settings) -> HostOriginPolicy:
    """The Host and Origin rules of a server with these settings."""
    return HostOriginPolicy.build(settings.host, settings.port, settings.allowed_hosts, settings.cors_origins)


def harden(app: FastAPI, settings: Settings) -> None:
    """Install the checks; call after the API routers and before the static page's mount."""
    app.state.auth_limiter = FailedAuthLimiter()
    install_safe_error_handlers(app)
    install_api_fallback(app)
    app.add_middleware(RequestGuard, max_body_bytes=settings.max_body_bytes, body_timeout_s=settings.request_timeout_s)
    app.add_middleware(HostOriginMiddleware, policy=policy_of(settings))


WORKER_THREADS = 8
"""Threads running the plain-function routes at once (anyio's default is 40).

Every one of them competes for the interpreter lock with the e-stop listener: with 40
busy history fetches the listener waited up to 30 ms for it. Requests beyond this many
wait for a free thread instead.
"""


async def start_estop_listener(app: FastAPI, line: EstopLine) -> EstopProcess:
    """Start the e-stop listener's process of ``app`` (its settings' host and e-stop port).

    ``line`` is the e-stop button the listener presses; the control service hands it to
    every session's loop. Also bounds the worker threads of the plain-function routes
    (:data:`WORKER_THREADS`). Call from the lifespan, on the server's event loop.

    Raises:
        OSError: The port cannot be bound.
    """
    anyio.to_thread.current_default_thread_limiter().total_tokens = WORKER_THREADS
    settings: Settings = app.state.settings
    listener = EstopProcess(
        line,
        host=settings.host,
        port=settings.effective_estop_port(),
        policy=policy_of(settings),
        token=settings.token,
    )
    await asyncio.to_thread(listener.start)
    app.state.estop_listener = listener
    return listener
