"""The viser relay: viser's page under ``/viser/`` and its WebSocket at ``/viser``.

viser binds loopback only; a browser on the ward reaches it through this app, with the
same token rules as the API (router dependency, checked before a WebSocket handshake is
accepted), so it needs one address, one port and one token.

- HTTP: ``GET /viser/<path>`` is fetched from viser with ``httpx.AsyncClient``. httpx
  decodes gzip, so ``Content-Encoding`` (and the length of the encoded body) are not
  forwarded with the decoded body.
- WebSocket: the viser client derives its socket URL from the page's (``/viser/`` ->
  ``/viser``, no trailing slash) and asks for the subprotocol ``viser-v<version>``;
  the relay opens the upstream socket with the same subprotocol, echoes it, and pumps
  messages both ways until either side closes.

The view is view-only: the scene holds no GUI control that can change a session, and
the relay only carries viser's own protocol. It adds the viewer's key to every request
upstream: viser's port refuses any client without it (:mod:`server.viewer.gate`).

The same routes serve the view port (:mod:`server.viewer.view_port`), whose app sets
``state.embed_script``: viser's page then loads that script first.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re

import httpx
import websockets
from fastapi import APIRouter, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import JSONResponse, RedirectResponse, Response
from websockets.asyncio.client import ClientConnection, connect
from websockets.typing import Subprotocol

router = APIRouter(tags=["viser"])
log = logging.getLogger("orthosis.server")

_HOP_HEADERS = frozenset(
    {"content-encoding", "content-length", "transfer-encoding", "connection", "keep-alive", "upgrade"}
)


def _viser_port(conn: Request | WebSocket) -> int | None:
    viewer = conn.app.state.viewer
    return None if viewer is None else viewer.port


def _gate_headers(conn: Request | WebSocket) -> dict[str, str]:
    """The key viser's port asks for (:mod:`server.viewer.gate`)."""
    viewer = conn.app.state.viewer
    return {} if viewer is None else dict(viewer.gate.headers)


@router.get("/viser", include_in_schema=False)
async def viser_root() -> RedirectResponse:
    """The page lives at ``/viser/`` (its socket URL is derived from it)."""
    return RedirectResponse("/viser/", status_code=307)


_RELAYED_PATH = re.compile(r"[A-Za-z0-9._~/-]{0,512}")
"""The paths of viser's files (its page, scripts, fonts): anything else is not relayed."""


@router.get("/viser/{path:path}", include_in_schema=False)
async def viser_http(path: str, request: Request) -> Response:
    """Relay a GET to viser's HTTP server (400 in JSON for a path no file of viser's can have)."""
    if not _RELAYED_PATH.fullmatch(path) or ".." in path.split("/"):
        return JSONResponse({"detail": "no such file of the 3D view"}, status_code=400)
    port = _viser_port(request)
    if port is None:
        return Response("the 3D view is disabled", status_code=503, media_type="text/plain")
    client: httpx.AsyncClient = request.app.state.viser_http
    try:
        upstream = await client.get(
            f"http://127.0.0.1:{port}/{path}", params=request.query_params, headers=_gate_headers(request)
        )
    except (httpx.HTTPError, httpx.InvalidURL) as exc:
        log.warning("viser relay: %s", exc)
        return Response("the 3D view is not reachable", status_code=502, media_type="text/plain")
    headers = {k: v for k, v in upstream.headers.items() if k.lower() not in _HOP_HEADERS}
    content = upstream.content
    script = getattr(request.app.state, "embed_script", None)
    if script and path in ("", "index.html") and upstream.status_code == 200:
        content = _with_script(content, script)
    return Response(content, status_code=upstream.status_code, headers=headers)


def _with_script(html: bytes, src: str) -> bytes:
    """viser's page with a script of ours first in its head (it runs before viser's own)."""
    tag = f'<script src="{src}"></script>'.encode()
    head = html.find(b"<head>")
    if head < 0:
        return tag + html
    return html[: head + 6] + tag + html[head + 6 :]


async def _downstream(upstream: ClientConnection, ws: WebSocket) -> None:
    async for message in upstream:
        if isinstance(message, bytes):
            await ws.send_bytes(message)
        else:
            await ws.send_text(message)


async def _upstream(ws: WebSocket, upstream: ClientConnection) -> None:
    while True:
        message = await ws.receive()
        if message["type"] == "websocket.disconnect":
            return
        data = message.get("bytes")
        if data is None:
            data = message.get("text")
        if data is not None:
            await upstream.send(data)


@router.websocket("/viser")
async def viser_ws(ws: WebSocket) -> None:
    """Relay the viser client's WebSocket, echoing its ``viser-v*`` subprotocol."""
    port = _viser_port(ws)
    offered = list(ws.scope.get("subprotocols") or [])
    protocol = next((p for p in offered if p.startswith("viser-v")), None)
    if port is None:
        await ws.close(code=1013, reason="the 3D view is disabled")
        return
    try:
        upstream = await connect(
            f"ws://127.0.0.1:{port}",
            subprotocols=[Subprotocol(protocol)] if protocol else None,
            additional_headers=_gate_headers(ws),
            max_size=None,
            compression=None,
            open_timeout=5,
        )
    except (OSError, websockets.exceptions.WebSocketException, TimeoutError) as exc:
        log.warning("viser relay: cannot reach viser: %s", exc)
        await ws.close(code=1011, reason="the 3D view is not reachable")
        return
    await ws.accept(subprotocol=upstream.subprotocol or protocol)
    tasks = [asyncio.ensure_future(_downstream(upstream, ws)), asyncio.ensure_future(_upstream(ws, upstream))]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        await upstream.close()
        with contextlib.suppress(RuntimeError, WebSocketDisconnect, OSError):
            await ws.close()
