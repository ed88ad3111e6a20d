"""``WS /ws/telemetry``: the live state at 50 Hz and the loop timing about once a second."""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any, Literal

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from server.deps import HubDep, ServiceDep
from server.telemetry import STOPPING, Delivery, Message, acknowledged_seq

router = APIRouter(tags=["telemetry"])

MAX_CLIENTS = 32
"""Telemetry sockets at once (each costs the server a message at 50 Hz); beyond: refused (1013, try later)."""


async def _read_acknowledgements(ws: WebSocket, delivery: Delivery, acked: asyncio.Event) -> None:
    """Read what the client sends until it closes; its acknowledgements go to ``delivery``."""
    while True:
        message = await ws.receive()
        if message["type"] == "websocket.disconnect":
            return
        seq = acknowledged_seq(message.get("text"))
        if seq is not None:
            delivery.acknowledge(seq)
            acked.set()


@router.websocket("/ws/telemetry")
async def telemetry(ws: WebSocket, hub: HubDep, service: ServiceDep) -> None:
    """JSON messages ``{"type": "state", "seq": N, ...}`` (50 Hz) and ``{"type": "timing", ...}`` (1 Hz).

    A client may answer ``{"type": "ack", "seq": N}``: it is then sent at most a few
    messages it has not acknowledged, the newest first when it is behind
    (:class:`~server.telemetry.Delivery`). The token is checked before the handshake is
    accepted (router dependency). Beyond :data:`MAX_CLIENTS` sockets the handshake is
    refused (close code 1013: try again later).
    """
    if hub.subscribers >= MAX_CLIENTS:
        await ws.close(code=1013, reason="too many telemetry clients")
        return
    await ws.accept()
    q = hub.subscribe()
    delivery = Delivery()
    acked = asyncio.Event()
    closed = asyncio.ensure_future(_read_acknowledgements(ws, delivery, acked))
    getter: asyncio.Future[Message] | None = None
    ack: asyncio.Future[Literal[True]] | None = None
    try:
        await ws.send_json({"type": "timing", **service.timing})
        while not closed.done():
            getter = getter or asyncio.ensure_future(q.get())
            ack = ack or asyncio.ensure_future(acked.wait())
            waits: set[asyncio.Future[Any]] = {getter, ack, closed}
            done, _ = await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
            if closed in done:
                break
            if getter in done:
                message = getter.result()
                getter = None
                if message is STOPPING:
                    await ws.close(code=1001)
                    break
                delivery.offer(message)
            if ack in done:
                ack = None
                acked.clear()
            for due in delivery.due():
                await ws.send_text(due.text)
    except (WebSocketDisconnect, RuntimeError, OSError):
        pass
    finally:
        hub.unsubscribe(q)
        for task in (getter, ack, closed):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task
