"""viser's own port, reached from outside the app: nothing without the relay's key.

A real server with the 3D view; the clients are raw httpx and websockets against
viser's loopback port, as another local user or a web page in the therapist's browser
would be. Through the app's relay, with the token, the view still works.
"""

from __future__ import annotations

import asyncio
from typing import Any

import httpx
import pytest
import viser
import websockets
from websockets.exceptions import InvalidStatus

from server.viewer.gate import KEY_HEADER
from testbed.servers import ServerThread

TOKEN = "gate-test-token"
PROTOCOL = f"viser-v{viser.__version__}"


@pytest.fixture(scope="module")
def server_settings() -> dict[str, Any]:
    return {"token": TOKEN, "viser_port": 0}


def _viser(srv: ServerThread) -> str:
    return f"127.0.0.1:{srv.state('viewer').port}"


def _ws(url: str, headers: dict[str, str]) -> tuple[int, bytes | str | None]:
    """The handshake's status and the first message (within 1 s) of a connection."""

    async def attempt() -> tuple[int, bytes | str | None]:
        try:
            async with websockets.connect(url, subprotocols=[PROTOCOL], additional_headers=headers) as ws:  # type: ignore[list-item]
                try:
                    return 101, await asyncio.wait_for(ws.recv(), 1.0)
                except (TimeoutError, websockets.ConnectionClosed):
                    return 101, None
        except InvalidStatus as exc:
            return exc.response.status_code, None

    return asyncio.run(attempt())


@pytest.mark.parametrize("headers", [{}, {"Origin": "http://evil.example"}, {KEY_HEADER: "guess"}])
def test_viser_port_refuses_http_without_the_key(srv: ServerThread, headers: dict[str, str]) -> None:
    for path in ("/", "/index.html", "/assets/", "/favicon.ico"):
        r = httpx.get(f"http://{_viser(srv)}{path}", headers=headers)
        assert r.status_code == 403, (path, r.status_code)
        assert b"<html" not in r.content.lower()


@pytest.mark.parametrize(
    "headers", [{}, {"Origin": "http://evil.example"}, {KEY_HEADER: "guess"}, {"Authorization": f"Bearer {TOKEN}"}]
)
def test_viser_port_refuses_the_websocket_without_the_key(srv: ServerThread, headers: dict[str, str]) -> None:
    status, first = _ws(f"ws://{_viser(srv)}", headers)
    assert status == 403
    assert first is None


def test_the_relay_with_the_token_still_shows_the_view(srv: ServerThread) -> None:
    auth = {"Authorization": f"Bearer {TOKEN}"}
    r = httpx.get(srv.url + "/viser/", headers=auth)
    assert r.status_code == 200 and b"<html" in r.content.lower()
    status, first = _ws(srv.ws_url + "/viser", auth)
    assert status == 101
    assert first is not None  # viser's scene messages flow through the relay
    assert _ws(srv.ws_url + "/viser", {})[0] == 403  # and the relay wants the token


def test_the_gate_counts_what_it_refused(srv: ServerThread) -> None:
    gate = srv.state("viewer").gate
    before = gate.refused
    httpx.get(f"http://{_viser(srv)}/")
    assert gate.refused == before + 1
