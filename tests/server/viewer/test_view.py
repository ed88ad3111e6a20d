"""Token enforcement and the viser 3D view through the app's relay (server bound with a token)."""

from __future__ import annotations

import asyncio
import json
import logging
import math
import socket
import time
from typing import Any

import httpx
import msgspec
import pytest
import viser
import websockets
import zstandard
from websockets.exceptions import InvalidStatus

from server.viewer import LegViewer
from server.viewer.scene import LEG_NODE_NAMES, knee_angle_rad
from testbed.servers import ServerThread
from tests.support.runtime import STALL_TOLERANT_SAFETY

TOKEN = "test-token-0123"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
VISER_PROTOCOL = f"viser-v{viser.__version__}"


@pytest.fixture(scope="module")
def server_settings() -> dict[str, Any]:
    return {"token": TOKEN, "viser_port": 0}


def test_token_is_required_everywhere_but_health(srv: ServerThread, client: httpx.Client) -> None:
    with httpx.Client(base_url=srv.url, timeout=10.0) as anon:
        assert anon.get("/api/health").status_code == 200
        assert anon.get("/api/health").json()["token_required"] is True
        for path in ("/api/status", "/api/subjects", "/api/sessions", "/api/presets", "/openapi.json", "/viser/"):
            assert anon.get(path).status_code == 401, path
        assert anon.post("/api/estop").status_code == 401
        assert anon.get("/api/status", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert anon.get("/api/status", params={"token": TOKEN}).status_code == 200
        assert anon.post("/api/login", json={"token": "wrong"}).status_code == 401
        r = anon.post("/api/login", json={"token": TOKEN})
        assert r.status_code == 200 and "httponly" in r.headers["set-cookie"].lower()
        assert anon.get("/api/status").status_code == 200  # the cookie is enough now
    assert client.get("/api/status").status_code == 200


def test_cors_is_closed_by_default(client: httpx.Client) -> None:
    r = client.get("/api/status", headers={"Origin": "http://evil.example"})
    assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
    preflight = client.options(
        "/api/estop", headers={"Origin": "http://evil.example", "Access-Control-Request-Method": "POST"}
    )
    assert "access-control-allow-origin" not in preflight.headers


async def _first_message(url: str, **kwargs: Any) -> Any:
    async with websockets.connect(url, open_timeout=5, **kwargs) as ws:
        return ws.subprotocol, await asyncio.wait_for(ws.recv(), 5.0)


def test_websockets_are_refused_without_the_token(srv: ServerThread) -> None:
    for path, kwargs in (("/ws/telemetry", {}), ("/viser", {"subprotocols": [VISER_PROTOCOL]})):
        with pytest.raises(InvalidStatus) as refused:
            asyncio.run(_first_message(srv.ws_url + path, **kwargs))
        assert refused.value.response.status_code == 403, path
    _, text = asyncio.run(_first_message(srv.ws_url + "/ws/telemetry", additional_headers=AUTH))
    assert json.loads(text)["type"] in ("state", "timing")
    cookie = {"Cookie": f"orthosis_token={TOKEN}"}
    _, text = asyncio.run(_first_message(srv.ws_url + "/ws/telemetry", additional_headers=cookie))
    assert json.loads(text)["type"] in ("state", "timing")


def test_viser_page_and_socket_through_the_relay(srv: ServerThread, client: httpx.Client) -> None:
    r = client.get("/viser/", headers={"Accept-Encoding": "gzip"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "content-encoding" not in r.headers and b"<html" in r.content[:2000].lower()
    protocol, message = asyncio.run(
        _first_message(srv.ws_url + "/viser", subprotocols=[VISER_PROTOCOL], additional_headers=AUTH)
    )
    assert protocol == VISER_PROTOCOL
    assert isinstance(message, bytes) and len(message) > 16
    assert srv.state("viewer").info["port"] != srv.settings.port


def test_scene_holds_the_leg(srv: ServerThread) -> None:
    scene = srv.state("viewer").server.scene
    for name in LEG_NODE_NAMES:
        assert scene.get_handle_by_name(name) is not None, name


def _decode(frame: bytes) -> list[dict[str, Any]]:
    """Messages of one viser frame: [u64 raw size][u64 zstd size][zstd msgpack]..."""
    raw_size = int.from_bytes(frame[0:8], "little")
    size = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + size], max_output_size=raw_size)
    return list(msgspec.msgpack.decode(inner)["messages"])


HELD_RAD = -0.6


async def _watch_knee(url: str, client: httpx.Client, seconds: float) -> list[tuple[float, float]]:
    """(status q_rad, knee angle the relayed view last set) while the session holds its angle.

    Pairs are taken once the relayed knee has reached the held angle: the view sends at
    its own rate, and on a busy machine it reaches the hold a while after the loop.
    """
    viewer_angle = math.nan
    pairs: list[tuple[float, float]] = []
    give_up_at = time.monotonic() + 10.0
    async with websockets.connect(url, subprotocols=[VISER_PROTOCOL], additional_headers=AUTH, max_size=None) as ws:
        t0 = time.monotonic()
        reached = False
        while time.monotonic() - t0 < seconds:
            reached = reached or abs(viewer_angle - HELD_RAD) < 0.05
            if not reached:
                t0 = time.monotonic()  # not there yet: the watch starts when it is
                if time.monotonic() > give_up_at:
                    break
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.2)
            except TimeoutError:
                continue
            assert isinstance(frame, bytes)
            for m in _decode(frame):
                if m.get("type") == "SetOrientationMessage" and m.get("name") == "/leg/knee":
                    viewer_angle = knee_angle_rad(tuple(m["wxyz"]))
            status = await asyncio.to_thread(lambda: client.get("/api/status").json())
            if reached and status["state"] == "running" and (status["t_s"] or 0.0) > 1.8:
                pairs.append((status["q_rad"], viewer_angle))
    return pairs


def test_the_knee_the_view_shows_follows_the_status(srv: ServerThread, client: httpx.Client) -> None:
    viewer = srv.state("viewer")
    sid = client.post("/api/subjects", json={"code": "V01", "body_mass_kg": 70, "height_m": 1.75}).json()["id"]
    rest = viewer.shown_knee_angle_rad()
    body = {
        "subject_id": sid,
        "trajectory": {"kind": "hold", "angle_rad": HELD_RAD, "duration_s": 12.0},
        "safety": STALL_TOLERANT_SAFETY,
        "fade_in_s": 1.0,
    }
    assert client.post("/api/sessions", json=body).status_code == 201
    pairs = asyncio.run(_watch_knee(srv.ws_url + "/viser", client, 1.5))
    assert len(pairs) >= 5
    for status_q, relayed_q in pairs:
        assert abs(relayed_q - status_q) < 0.05, (relayed_q, status_q)
        assert abs(status_q + 0.6) < 0.1
    shown = viewer.shown_knee_angle_rad()
    assert abs(shown - client.get("/api/status").json()["q_rad"]) < 0.05
    assert abs(shown - rest) > 0.5  # it moved from the resting leg to the held angle
    client.post("/api/estop")


def test_viser_port_taken_is_detected(caplog: pytest.LogCaptureFixture) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        taken = s.getsockname()[1]
        viewer = LegViewer(lambda: {"state": "idle", "session_id": None}, port=taken)
        with caplog.at_level(logging.WARNING, logger="orthosis.viewer"):
            viewer.start()
        try:
            assert viewer.info["port_moved"] is True and viewer.port != taken
            assert "taken" in caplog.text
        finally:
            viewer.stop()
