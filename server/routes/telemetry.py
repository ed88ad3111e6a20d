"""``WS /ws/telemetry``: the live state at 50 Hz and the loop timing about once a second."""

from __future__ import annotations

import asyncio
import contextlib

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from server.deps import HubDep, ServiceDep

router = APIRouter(tags=["telemetry"])

MAX_CLIENTS = 32
"""Telemetry sockets at once (each costs the server a message at 50 Hz); beyond: refused (1013, try later)."""


async def _wait_closed(ws: WebSocket) -> None:
    """Read (and ignore) what the client sends until it closes."""
    while True:
        message = await ws.receive()
        if message["type"] == "websocket.disconnect":
            return


@router.websocket("/ws/telemetry")
async def telemetry(ws: WebSocket, hub: HubDep, service: ServiceDep) -> None:
    """JSON messages ``{"type": "state", ...}`` (50 Hz) and ``{"type": "timing", ...}`` (1 Hz).

    The token is checked before the handshake is accepted (router dependency). Beyond
    :data:`MAX_CLIENTS` sockets the handshake is refused (close code 1013: try again later).
    """
    if hub.subscribers >= MAX_CLIENTS:
        await ws.close(code=1013, reason="too many telemetry clients")
        return
    await ws.accept()
    q = hub.subscribe()
    closed = asyncio.ensure_future(_wait_closed(ws))
    try:
        await ws.send_json({"type": "timing", **service.timing})
        while not closed.done():
            getter = asyncio.ensure_future(q.get())
            done, _ = await asyncio.wait({getter, closed}, return_when=asyncio.FIRST_COMPLETED)
            if getter not in done:
                getter.cancel()
                break
            text = getter.result()
            if not text:  # the server is stopping
                await ws.close(code=1001)
                break
            await ws.send_text(text)
    except (WebSocketDisconnect, RuntimeError, OSError):
        pass
    finally:
        hub.unsubscribe(q)
        closed.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await closed
