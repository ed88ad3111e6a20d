"""The viser relay on a port of its own, from which the page embeds the 3D view.

A same-origin frame shares its page's main thread: the viser client (a few MB of
script, and WebGL drawn in software on a computer without a GPU) then held up the page,
its E-STOP button included, for up to 11 s while it loaded. Served from another port,
the frame is another origin; with ``Origin-Agent-Cluster: ?1`` on its answers chromium
gives it a renderer process of its own, so nothing the view does can delay the page.

The relay here serves the same ``/viser/`` page and socket as the main port's
(:mod:`server.routes.viser_relay`), with the same token rules (the login cookie is sent
to every port of the host) and Host/Origin rules, and adds to viser's page the embed
script (``web/viser-embed.js``): the Escape key inside the frame is passed to the page
as E-STOP, viser's panel and notices are folded away, and the frame rate is capped when
the page asks.

It runs as a second uvicorn server on the app's event loop, started and stopped by the
lifespan; port 0 takes any free port (``/api/health`` tells the page which).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from collections.abc import Awaitable, Callable, Iterator, MutableMapping
from pathlib import Path
from typing import Any

import uvicorn
from fastapi import Depends, FastAPI
from fastapi.responses import FileResponse, Response

from server.http.auth import require_token
from server.http.connections import uvicorn_options
from server.http.host_origin import HostOriginMiddleware, HostOriginPolicy
from server.http.ratelimit import FailedAuthLimiter
from server.routes import viser_relay
from server.settings import Settings

log = logging.getLogger("orthosis.server")

EMBED_SCRIPT = "viser-embed.js"
"""The page's file added to viser's page (``<script src="/viser-embed.js">``)."""

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]


class OriginAgentCluster:
    """ASGI middleware: every HTTP answer asks for an origin-keyed agent cluster (its own process)."""

    def __init__(self, app: Callable[[Scope, Receive, Send], Awaitable[None]]) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_header(message: Message) -> None:
            if message["type"] == "http.response.start":
                message["headers"] = [*message.get("headers", []), (b"origin-agent-cluster", b"?1")]
            await send(message)

        await self.app(scope, receive, send_with_header)


def relay_app(main: FastAPI, policy: HostOriginPolicy, web_dir: Path) -> FastAPI:
    """The small app of the view port: the viser relay, the embed script, nothing else."""
    relay = FastAPI(docs_url=None, redoc_url=None, openapi_url=None)
    relay.state.settings = main.state.settings
    relay.state.auth_limiter = FailedAuthLimiter()
    relay.state.embed_script = f"/{EMBED_SCRIPT}"
    relay.include_router(viser_relay.router, dependencies=[Depends(require_token)])
    script = web_dir / EMBED_SCRIPT

    @relay.get(f"/{EMBED_SCRIPT}", include_in_schema=False)
    async def embed_script() -> Response:
        if not script.is_file():
            return Response("", media_type="application/javascript")
        return FileResponse(script, media_type="application/javascript", headers={"Cache-Control": "no-cache"})

    relay.add_middleware(HostOriginMiddleware, policy=policy)
    relay.add_middleware(OriginAgentCluster)
    return relay


class _Server(uvicorn.Server):
    """A uvicorn server that leaves the process' signals to the main server."""

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        yield


class ViewPortServer:
    """The view port's uvicorn server on the current event loop.

    Args:
        main: The app (its state holds the viewer and the relay's HTTP client).
        settings: The server's settings (host, view port, header timeout).
        policy: The Host/Origin rules (the view port's own page is its own origin).
    """

    def __init__(self, main: FastAPI, settings: Settings, policy: HostOriginPolicy) -> None:
        self.app = relay_app(main, policy, settings.resolved_web_dir())
        self.settings = settings
        self.port: int | None = None
        self._server: _Server | None = None
        self._task: asyncio.Task[None] | None = None

    def share(self, **state: Any) -> None:
        """Give the relay the objects the lifespan made (``viewer``, ``viser_http``)."""
        for name, value in state.items():
            setattr(self.app.state, name, value)

    async def start(self) -> int:
        """Bind the port and serve; returns the port.

        Raises:
            OSError: The port cannot be bound.
        """
        family = socket.AF_INET6 if ":" in self.settings.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.settings.host, self.settings.view_port))
            sock.listen(128)
        except OSError:
            sock.close()
            raise
        self.port = int(sock.getsockname()[1])
        config = uvicorn.Config(
            self.app,
            log_level="warning",
            lifespan="off",
            access_log=False,
            **uvicorn_options(header_timeout_s=self.settings.request_timeout_s),
        )
        self._server = _Server(config)
        self._task = asyncio.create_task(self._server.serve(sockets=[sock]))
        for _ in range(200):
            if self._server.started or self._task.done():
                break
            await asyncio.sleep(0.01)
        log.info("3D view embedded from port %d", self.port)
        return self.port

    async def stop(self) -> None:
        """Stop serving (open view sockets are closed)."""
        if self._server is not None and self._task is not None:
            self._server.should_exit = True
            self._server.force_exit = True
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._task, 5.0)
        self._server = None
        self._task = None
