"""The main port cannot be exhausted without a token: dribbled headers and idle sockets leave room for the stop.

The issue's reproduction against the real app on loopback: 520 connections dribbling a
header made every request answer a plain-text 503, Stop and the page included; 520
idle WebSockets did the same. Here 520 dribblers, then 100 telemetry sockets, while
status, the page and Stop are asked for.
"""

from __future__ import annotations

import asyncio
import socket

import httpx
import websockets
from websockets.exceptions import InvalidStatus

from server.routes.telemetry import MAX_CLIENTS
from testbed.servers import ServerThread


def test_dribbled_headers_cannot_hold_the_port(srv: ServerThread) -> None:
    dribblers = []
    try:
        for _ in range(520):
            s = socket.create_connection(("127.0.0.1", srv.settings.port), timeout=5)
            s.sendall(b"GET /api/status HTTP/1.1\r\nHo")
            dribblers.append(s)
        with httpx.Client(base_url=srv.url, timeout=5.0) as client:
            for _ in range(5):
                assert client.get("/api/status").status_code == 200
                assert client.get("/").status_code == 200
                assert client.post("/api/sessions/123456/stop").status_code == 404
                assert client.post("/api/estop").status_code == 202
    finally:
        for s in dribblers:
            s.close()


async def _sockets(url: str, n: int) -> tuple[int, int]:
    """Open ``n`` telemetry sockets; (accepted, refused)."""
    opened, refused = [], 0
    try:
        for _ in range(n):
            try:
                opened.append(await websockets.connect(url, open_timeout=5))
            except InvalidStatus:
                refused += 1
        return len(opened), refused
    finally:
        await asyncio.gather(*(ws.close() for ws in opened))


def test_idle_telemetry_sockets_are_bounded(srv: ServerThread) -> None:
    url = srv.ws_url + "/ws/telemetry"

    async def scenario() -> tuple[tuple[int, int], int]:
        task = asyncio.ensure_future(_sockets(url, 100))
        while not task.done():
            await asyncio.sleep(0.05)
        result = task.result()
        async with httpx.AsyncClient(base_url=srv.url, timeout=5.0) as client:
            status = (await client.get("/api/status")).status_code
        return result, status

    (accepted, refused), status = asyncio.run(scenario())
    assert accepted == MAX_CLIENTS and refused == 100 - MAX_CLIENTS
    assert status == 200
