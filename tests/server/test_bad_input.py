"""Bad input answers a clear 4xx naming the field, never a 500, and nothing is half-written.

The real app under uvicorn on a loopback port (no 3D view). Each case is one the issue
found: non-finite JSON numbers, integers beyond 64 bits, booleans in number fields,
oversized or slow bodies, overflowing time filters, physical overrides out of range.
"""

from __future__ import annotations

import json
import math
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from control_core.safety import SafetyLimits
from control_core.validation import domains
from server.schemas.sessions import SafetyBody
from server.settings import Settings
from testbed.servers import ServerThread

BIG = "9223372036854775808"  # 2^63


@pytest.fixture(scope="module")
def server_settings() -> dict[str, Any]:
    return {"viewer": False, "request_timeout_s": 1.0}


def post_raw(client: httpx.Client, path: str, text: str) -> httpx.Response:
    return client.post(path, content=text, headers={"content-type": "application/json"})


def the_field(r: httpx.Response) -> list[str | int]:
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert isinstance(detail, list) and detail
    return list(detail[0]["loc"])


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "1e400", "-1e400"])
def test_non_finite_numbers_answer_422_naming_the_field(client: httpx.Client, token: str) -> None:
    r = post_raw(client, "/api/subjects", f'{{"code": "NF", "body_mass_kg": {token}, "height_m": 1.7}}')
    assert the_field(r) == ["body", "body_mass_kg"]
    assert "finite" in r.json()["detail"][0]["msg"]
    nested = f'{{"subject_id": 1, "trajectory": {{"kind": "sine", "amplitude_rad": {token}}}}}'
    assert the_field(post_raw(client, "/api/sessions", nested)) == ["body", "trajectory", "amplitude_rad"]


def test_integers_beyond_64_bits_answer_422(client: httpx.Client) -> None:
    assert the_field(client.get(f"/api/subjects/{BIG}")) == ["path", "subject_id"]
    assert the_field(client.get(f"/api/sessions/{BIG}/events")) == ["path", "session_id"]
    assert the_field(client.get(f"/api/subjects?offset={BIG}")) == ["query", "offset"]
    assert the_field(client.get(f"/api/sessions?subject_id={BIG}")) == ["query", "subject_id"]
    assert the_field(post_raw(client, "/api/sessions", '{"subject_id": 7436337752542329204165836}')) == [
        "body",
        "subject_id",
    ]
    assert the_field(client.post("/api/sessions", json={"subject_id": 2**63})) == ["body", "subject_id"]
    huge = "9" * 5000  # beyond Python's default int parsing limit too
    assert the_field(post_raw(client, "/api/subjects", f'{{"code": "X", "body_mass_kg": {huge}, "height_m": 1.7}}'))


@pytest.mark.parametrize("value", ["1e308", "inf", "-inf", "nan", "-1", "1e400"])
def test_time_filters_out_of_range_answer_422(client: httpx.Client, value: str) -> None:
    assert the_field(client.get("/api/sessions", params={"since": value})) == ["query", "since"]
    assert the_field(client.get("/api/sessions", params={"until": value})) == ["query", "until"]


def test_sample_windows_out_of_range_answer_422(client: httpx.Client) -> None:
    assert the_field(client.get("/api/sessions/1/samples", params={"t0": 0, "t1": 1e308})) == ["query", "t1"]


def test_booleans_are_not_numbers(client: httpx.Client) -> None:
    body = {"code": "BOOL", "body_mass_kg": 60, "height_m": 1.7, "plant_overrides": {"orthosis_inertia_kgm2": False}}
    r = client.post("/api/subjects", json=body)
    assert the_field(r) == ["body", "plant_overrides", "orthosis_inertia_kgm2"]
    assert "boolean" in r.json()["detail"][0]["msg"]
    assert the_field(client.post("/api/sessions", json={"subject_id": True})) == ["body", "subject_id"]
    assert the_field(client.post("/api/subjects", json={"code": "B2", "body_mass_kg": True, "height_m": 1.7})) == [
        "body",
        "body_mass_kg",
    ]
    nested = {"subject_id": 1, "trajectory": {"amplitude_rad": False}, "safety": {"max_stall_s": True}}
    assert the_field(client.post("/api/sessions", json=nested)) == ["body", "trajectory", "amplitude_rad"]
    assert all(s["code"] not in ("BOOL", "B2") for s in client.get("/api/subjects").json())


def test_an_inertia_the_leg_cannot_have_is_refused(client: httpx.Client) -> None:
    body = {"code": "TINY", "body_mass_kg": 60, "height_m": 1.7, "plant_overrides": {"inertia_override_kgm2": 1.2e-7}}
    assert the_field(client.post("/api/subjects", json=body)) == ["body", "plant_overrides", "inertia_override_kgm2"]
    heavy_friction = {"coulomb_nm": 3.0, "viscous_nm_s_rad": 10.0, "orthosis_inertia_kgm2": 0.0}
    light = {"code": "LIGHT", "body_mass_kg": 10, "height_m": 0.8, "plant_overrides": heavy_friction}
    r = client.post("/api/subjects", json=light)
    assert the_field(r) == ["body", "plant_overrides", "orthosis_inertia_kgm2"]
    assert "diverge" in r.json()["detail"][0]["msg"]


def test_a_422_never_echoes_a_large_input(client: httpx.Client) -> None:
    big_text = "x" * 60_000
    r = client.post("/api/subjects", json={"code": big_text, "body_mass_kg": 60, "height_m": 1.7})
    assert r.status_code == 422
    assert len(r.content) < 2000, len(r.content)
    listed = client.post("/api/login", json=[0] * 20_000)
    assert listed.status_code == 422 and len(listed.content) < 2000


def test_bodies_over_the_limit_answer_413_before_parsing(srv: ServerThread, client: httpx.Client) -> None:
    limit = srv.settings.max_body_bytes
    too_big = json.dumps({"token": "x" * limit})
    r = post_raw(client, "/api/login", too_big)
    assert r.status_code == 413 and "larger than" in r.json()["detail"]

    def chunks() -> Iterator[bytes]:  # no Content-Length: chunked transfer encoding
        for _ in range(limit // 1000 + 10):
            yield b" " * 1000

    r = httpx.post(srv.url + "/api/login", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert client.get("/api/health").status_code == 200


def test_a_body_that_arrives_too_slowly_answers_408(srv: ServerThread) -> None:
    with socket.create_connection(("127.0.0.1", srv.settings.port), timeout=10) as s:
        head = (
            "POST /api/login HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            "Content-Type: application/json\r\nContent-Length: 100\r\n\r\n"
        )
        s.sendall(head.encode() + b'{"token": ')
        t0 = time.monotonic()
        answer = s.recv(4096)
        waited_s = time.monotonic() - t0
    assert answer.startswith(b"HTTP/1.1 408"), answer
    assert 0.8 <= waited_s < 5.0, waited_s


def test_headers_that_never_end_close_the_connection(srv: ServerThread) -> None:
    with socket.create_connection(("127.0.0.1", srv.settings.port), timeout=10) as s:
        s.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        t0 = time.monotonic()
        deadline = t0 + 5.0
        closed = False
        while time.monotonic() < deadline:
            s.sendall(b"X-Slow: 1\r\n")  # a byte now and then, never the blank line
            s.settimeout(0.2)
            try:
                if s.recv(4096) == b"":
                    closed = True
                    break
            except TimeoutError:
                continue
            except (ConnectionResetError, BrokenPipeError):
                closed = True
                break
        assert closed, "the server kept a connection whose headers never ended"
        assert time.monotonic() - t0 >= 0.8


def test_options_and_unknown_api_paths_answer_json(client: httpx.Client) -> None:
    r = client.options("/api/subjects")
    assert r.status_code == 405 and set(r.headers["allow"].split(", ")) == {"GET", "POST"}
    assert client.request("PUT", "/api/status").status_code == 405
    r = client.get("/api/no/such/thing")
    assert r.status_code == 404 and r.headers["content-type"] == "application/json"


def test_bad_json_answers_422(client: httpx.Client) -> None:
    r = post_raw(client, "/api/subjects", '{"code": "X", ')
    assert r.status_code == 422
    assert r.json()["detail"][0]["type"] == "json_invalid"


def test_nothing_was_written_by_refused_requests(srv: ServerThread, client: httpx.Client) -> None:
    assert client.get("/api/sessions").json()["total"] == 0
    codes = {s["code"] for s in client.get("/api/subjects").json()}
    assert not codes & {"NF", "BOOL", "B2", "TINY", "LIGHT", "X"}


def test_the_settings_reject_an_impossible_limit(tmp_path: Path) -> None:
    from server.settings import SettingsError

    with pytest.raises(SettingsError):
        Settings(db_path=tmp_path / "x.sqlite3", max_body_bytes=10).check()


def test_a_safety_limit_outside_the_cores_domain_answers_422_at_its_field(client: httpx.Client) -> None:
    """The schema's bounds are the ones ``SafetyLimits`` declares (the API and the core refuse alike)."""
    for name, domain in domains(SafetyLimits).items():
        if name not in SafetyBody.model_fields:
            continue  # derived by the planner, not asked of the user
        assert math.isfinite(domain.hi), name
        body = {"subject_id": 1, "safety": {name: domain.hi * 2 + 1}}
        r = client.post("/api/sessions", json=body)
        assert the_field(r) == ["body", "safety", name], name
