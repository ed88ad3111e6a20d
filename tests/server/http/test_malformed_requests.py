"""Malformed heads and paths answer 400 in JSON, and the small gaps of the fuzzing are closed at the field.

Against the real app on loopback (raw TCP for what no HTTP client sends). Before: a
malformed ``Origin`` on any POST or WebSocket, a ``Host`` with a non-ASCII port digit on
every route, a NUL or a 5,000-character path under ``/viser/`` answered a plain-text 500;
a protocol's ``settings.backend`` was stored unchecked, numbers given as text were
coerced, ``1e-400`` underflowed to 0 and was taken, a sweep ran for 5e-324 s, and an
empty population name was accepted while an emoji was "not valid TOML".
"""

from __future__ import annotations

import json
import socket

import httpx
import pytest

from sweeps.config import parse_config
from sweeps.toml_text import dumps
from testbed.servers import ServerThread
from tests.support.sweep import SMALL

FORBIDDEN = ("Traceback", "Internal Server Error")


def raw(srv: ServerThread, head: bytes) -> tuple[int, bytes]:
    """Status and body of one raw request to the main port."""
    with socket.create_connection(("127.0.0.1", srv.settings.port), timeout=10) as sock:
        sock.sendall(head)
        data = b""
        while chunk := sock.recv(65536):
            data += chunk
    status = int(data.split(b" ", 2)[1])
    return status, data.partition(b"\r\n\r\n")[2]


@pytest.mark.parametrize(
    "head",
    [
        b"POST /api/estop HTTP/1.1\r\nHost: 127.0.0.1\r\nOrigin: http://[x\r\n"
        b"Content-Length: 0\r\nConnection: close\r\n\r\n",
        b"GET /api/status HTTP/1.1\r\nHost: localhost:\xb2\r\nConnection: close\r\n\r\n",
        b"GET / HTTP/1.1\r\nHost: localhost:\xb2\r\nConnection: close\r\n\r\n",
        b"GET /viser/report.md%00.png HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n",
        b"GET /viser/" + b"a" * 5000 + b" HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n",
        b"GET /viser/../../etc/passwd HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n",
    ],
    ids=["origin-ipv6", "host-superscript-api", "host-superscript-page", "viser-nul", "viser-long", "viser-dotdot"],
)
def test_a_malformed_head_or_path_answers_400_in_json(srv: ServerThread, head: bytes) -> None:
    status, body = raw(srv, head)
    assert status == 400, body
    assert "detail" in json.loads(body)
    assert not any(word.encode() in body for word in FORBIDDEN)


def test_a_websocket_with_a_malformed_origin_is_refused_not_failed(srv: ServerThread) -> None:
    head = (
        b"GET /ws/telemetry HTTP/1.1\r\nHost: 127.0.0.1\r\nOrigin: http://[x\r\nUpgrade: websocket\r\n"
        b"Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )
    status, _ = raw(srv, head)
    assert status in (400, 403)


def loc_of(r: httpx.Response) -> list[list[str | int]]:
    assert r.status_code == 422, r.text
    return [item["loc"] for item in r.json()["detail"]]


def test_a_protocols_backend_is_checked_when_it_is_saved(client: httpx.Client) -> None:
    r = client.post("/api/protocols", json={"name": "bad backend", "settings": {"backend": "bogus\u0000"}})
    assert ["body", "settings", "backend"] in loc_of(r)
    assert not [p for p in client.get("/api/protocols").json() if p["name"] == "bad backend"]


def test_numbers_given_as_text_or_underflowing_are_refused_at_their_field(client: httpx.Client) -> None:
    r = client.post("/api/subjects", json={"code": "MAL1", "body_mass_kg": 70, "height_m": 1.75})
    assert r.status_code == 201, r.text
    subject_id = r.json()["id"]
    sid = client.post("/api/sessions", json={"subject_id": subject_id, "trajectory": {"duration_s": 0.5}}).json()["id"]
    assert ["body", "borg_cr10"] in loc_of(client.put(f"/api/sessions/{sid}/notes", json={"borg_cr10": "7"}))
    assert ["body", "body_mass_kg"] in loc_of(
        client.post("/api/subjects", json={"code": "MAL2", "body_mass_kg": "70", "height_m": 1.75})
    )
    tiny = b'{"pain_nrs": 1e-400}'
    r = client.put(f"/api/sessions/{sid}/notes", content=tiny, headers={"content-type": "application/json"})
    assert ["body", "pain_nrs"] in loc_of(r)
    assert "underflows" in r.text
    client.post("/api/estop")


def test_sweeps_refuse_a_vanishing_duration_and_an_empty_population_name(client: httpx.Client) -> None:
    r = client.post("/api/sweeps", json={"sweep": {"tracking_duration_s": 5e-324}, "subjects": {"A": {"around": "A"}}})
    assert ["body", "sweep", "tracking_duration_s"] in loc_of(r)
    r = client.post("/api/sweeps", json={"subjects": {"": {"around": "A"}}})
    assert loc_of(r)[0][:2] == ["body", "subjects"]
    assert "a population's name must be" in r.text


def test_a_population_named_with_an_emoji_or_markup_is_text() -> None:
    base = parse_config(SMALL)
    assert base.populations
    for name in ("Gait lab \U0001f9b5", "<b>FAKE ALARM</b>", "$\\foo$", 'quote " and \\ back'):
        doc = {"sweep": {"cases": 2}, "subjects": {name: {"around": "A"}}}
        config = parse_config(dumps(doc))
        assert [p.name for p in config.populations] == [name]


def test_a_protocol_started_for_a_missing_patient_names_the_field(client: httpx.Client) -> None:
    r = client.post("/api/protocols", json={"name": "for nobody"})
    assert r.status_code == 201, r.text
    pid = r.json()["id"]
    assert ["body", "subject_id"] in loc_of(
        client.post(f"/api/protocols/{pid}/start", json={"subject_id": 3269382219636})
    )
    assert client.post("/api/protocols/999999/start", json={"subject_id": 1}).status_code == 404


@pytest.mark.parametrize(
    "path", ["/api/sessions/%096/export.csv", "/api/sessions/%206", "/api/subjects/1%20", "/api/sessions/%D9%A1"]
)
def test_a_path_id_is_digits_only(client: httpx.Client, path: str) -> None:
    r = client.get(path)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][0] == "path", r.text
