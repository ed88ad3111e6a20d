"""``WS /ws/telemetry``: a reader that acknowledges sees the newest state, however slowly it reads.

The per-socket flow control (:class:`server.telemetry.Delivery`) alone, then the real app on
a loopback port with a slow reader.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
import websockets

from server.telemetry import Delivery, Message, acknowledged_seq
from testbed.servers import ServerThread
from tests.support.runtime import STALL_TOLERANT_SAFETY

SINE = {"kind": "sine", "centre_rad": -0.8, "amplitude_rad": 0.6, "period_s": 1.0, "duration_s": 30}


def state(seq: int) -> Message:
    return Message("state", seq, f"state {seq}")


def timing(seq: int) -> Message:
    return Message("timing", seq, f"timing {seq}")


def test_a_client_that_never_acknowledges_gets_every_message_as_it_comes() -> None:
    delivery = Delivery(window=2)
    sent = []
    for seq in range(1, 11):
        delivery.offer(state(seq))
        sent += [m.seq for m in delivery.due()]
    assert sent == list(range(1, 11))


def test_an_acknowledging_client_has_at_most_the_window_unread_and_gets_the_newest_next() -> None:
    delivery = Delivery(window=2)
    delivery.acknowledge(0)
    delivery.offer(state(1))
    assert [m.seq for m in delivery.due()] == [1]
    delivery.offer(state(2))
    assert [m.seq for m in delivery.due()] == [2]
    for seq in range(3, 9):  # the client reads nothing meanwhile
        delivery.offer(state(seq))
        assert delivery.due() == []
    delivery.offer(timing(9))
    delivery.acknowledge(1)
    assert [m.text for m in delivery.due()] == ["state 8"]  # 3..7 were replaced, never sent
    delivery.acknowledge(8)
    assert [m.text for m in delivery.due()] == ["timing 9"]


def test_an_acknowledgement_of_a_number_never_sent_only_opens_the_window() -> None:
    delivery = Delivery(window=2)
    delivery.acknowledge(10**9)
    for seq in (1, 2, 3):
        delivery.offer(state(seq))
    assert [m.seq for m in delivery.due()] == [3]


@pytest.mark.parametrize(
    ("text", "seq"),
    [
        ('{"type":"ack","seq":7}', 7),
        ('{"type":"ack","seq":true}', None),
        ('{"type":"ack","seq":"7"}', None),
        ('{"type":"ack","seq":7.5}', None),
        ('{"type":"hello","seq":7}', None),
        ("[1,2]", None),
        ("not json", None),
        ("", None),
        (None, None),
    ],
)
def test_only_a_well_formed_acknowledgement_counts(text: str | None, seq: int | None) -> None:
    assert acknowledged_seq(text) == seq


@pytest.fixture(scope="module")
def running(srv: ServerThread, client: httpx.Client) -> Iterator[int]:
    """A 30 s session running while the module's tests read its telemetry."""
    r = client.post("/api/subjects", json={"code": "T01", "body_mass_kg": 64, "height_m": 1.76})
    assert r.status_code == 201, r.text
    body = {"subject_id": r.json()["id"], "trajectory": SINE, "safety": STALL_TOLERANT_SAFETY}
    r = client.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    yield int(r.json()["id"])
    client.post("/api/estop")


async def read_slowly(url: str, seconds: float, *, acknowledge: bool, junk: list[str] | None = None) -> dict[str, Any]:
    """Read one message every 0.1 s for ``seconds``; the last state message read."""
    async with websockets.connect(url, max_size=None) as ws:
        for text in junk or []:
            await ws.send(text)
        last: dict[str, Any] = {}
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            message = json.loads(await asyncio.wait_for(ws.recv(), 5.0))
            await asyncio.sleep(0.1)
            if acknowledge and "seq" in message:
                await ws.send(json.dumps({"type": "ack", "seq": message["seq"]}))
            if message["type"] == "state":
                last = message
        return last


def test_a_reader_that_acknowledges_sees_the_newest_state_however_slowly_it_reads(
    srv: ServerThread, client: httpx.Client, running: int
) -> None:
    # Before the acknowledgements, a reader taking one message every 0.1 s fell 0.8 s
    # further behind each second (4 s after 5 s, 20 s after 25 s): the socket's buffers
    # held what the server's small queue would have dropped.
    last = asyncio.run(read_slowly(srv.ws_url + "/ws/telemetry", 5.0, acknowledge=True))
    now = client.get("/api/status").json()
    assert last["session_id"] == running and now["state"] == "running"
    assert now["t_s"] - last["t_s"] < 1.0, (now["t_s"], last["t_s"])


def test_junk_from_the_client_neither_closes_the_socket_nor_stops_its_messages(
    srv: ServerThread, client: httpx.Client, running: int
) -> None:
    junk = ["not json", '{"type":"ack","seq":"x"}', '{"type":"ack","seq":true}', "[]", "x" * 500_000]
    last = asyncio.run(read_slowly(srv.ws_url + "/ws/telemetry", 1.0, acknowledge=False, junk=junk))
    assert last["session_id"] == running and last["state"] == "running"
