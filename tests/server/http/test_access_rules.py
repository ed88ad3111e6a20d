"""Host and Origin rules, the e-stop listener, and the back-off on wrong tokens.

Two real servers on loopback ports: one without a token (the no-token loopback mode of
the issue), one with a token. Browsers are stood in for by the headers they send
(``Origin``, ``Host``), which is what the server sees of them.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Iterator

import httpx
import pytest
import websockets
from websockets.exceptions import InvalidStatus

from server.settings import Settings
from testbed.servers import ServerThread
from tests.support.runtime import STALL_TOLERANT_SAFETY

TOKEN = "a-long-enough-test-token"
EVIL = "http://evil.example"


@pytest.fixture(scope="module")
def open_srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerThread]:
    db = tmp_path_factory.mktemp("open") / "orthosis.sqlite3"
    with ServerThread(Settings(db_path=db, viewer=False, allowed_hosts=("orthosis.ward",))) as server:
        yield server


@pytest.fixture(scope="module")
def token_srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerThread]:
    db = tmp_path_factory.mktemp("token") / "orthosis.sqlite3"
    with ServerThread(Settings(db_path=db, viewer=False, token=TOKEN)) as server:
        yield server


def test_a_foreign_host_is_refused(open_srv: ServerThread) -> None:
    for host in ("evil.example", "evil.example:8000", "localhost.evil.example", "127.0.0.1.evil.example"):
        r = httpx.get(open_srv.url + "/api/status", headers={"host": host})
        assert r.status_code == 400, host
        assert "Host" in r.json()["detail"]
    for host in ("127.0.0.1", f"127.0.0.1:{open_srv.settings.port}", "localhost:1", "[::1]:8000", "orthosis.ward"):
        assert httpx.get(open_srv.url + "/api/status", headers={"host": host}).status_code == 200, host
    assert (
        httpx.get(open_srv.estop_url.replace("/api/estop", "/x"), headers={"host": "evil.example"}).status_code == 400
    )


def test_a_cross_site_post_is_refused_and_scripts_and_the_page_are_not(open_srv: ServerThread) -> None:
    r = httpx.post(open_srv.url + "/api/estop", headers={"origin": EVIL, "content-type": "text/plain"})
    assert r.status_code == 403
    r = httpx.post(open_srv.url + "/api/subjects", json={"code": "X1", "body_mass_kg": 60, "height_m": 1.7},
                   headers={"origin": EVIL})  # fmt: skip
    assert r.status_code == 403
    assert httpx.get(open_srv.url + "/api/subjects").json() == []
    assert httpx.post(open_srv.url + "/api/estop").status_code == 202  # a script: no Origin
    page = f"http://127.0.0.1:{open_srv.settings.port}"
    assert httpx.post(open_srv.url + "/api/estop", headers={"origin": page}).status_code == 202
    assert httpx.post(open_srv.url + "/api/estop", headers={"origin": "null"}).status_code == 403
    # Reading is not state-changing; the browser keeps a foreign page from reading it (no CORS).
    assert httpx.get(open_srv.url + "/api/status", headers={"origin": EVIL}).status_code == 200


def _ws_status(url: str, **headers: str) -> int:
    async def attempt() -> int:
        try:
            async with websockets.connect(url, additional_headers=headers, open_timeout=5):
                return 101
        except InvalidStatus as exc:
            return exc.response.status_code

    return asyncio.run(attempt())


def test_the_telemetry_socket_checks_the_origin(open_srv: ServerThread) -> None:
    url = open_srv.ws_url + "/ws/telemetry"
    assert _ws_status(url, Origin=EVIL) == 403
    assert _ws_status(url, Origin=f"http://localhost:{open_srv.settings.port}") == 101
    assert _ws_status(url) == 101


def test_the_estop_listener_stops_with_the_apps_rules(open_srv: ServerThread) -> None:
    url = open_srv.estop_url
    page = f"http://127.0.0.1:{open_srv.settings.port}"
    r = httpx.post(url, headers={"origin": page})
    assert r.status_code == 202
    assert set(r.json()) == {"id", "state", "accepted_wall_time"}
    assert r.headers["access-control-allow-origin"] == page
    assert r.headers["access-control-allow-credentials"] == "true"
    assert httpx.post(url, headers={"origin": EVIL}).status_code == 403
    assert "access-control-allow-origin" not in httpx.options(url, headers={"origin": EVIL}).headers
    assert httpx.options(url, headers={"origin": page}).status_code == 204
    assert httpx.get(url).status_code == 405
    assert httpx.post(url.replace("/api/estop", "/api/status")).status_code == 404
    health = httpx.get(open_srv.url + "/api/health").json()
    assert health["estop_port"] == open_srv.app.state.estop_listener.port


def test_the_estop_listener_needs_the_token(token_srv: ServerThread) -> None:
    url = token_srv.estop_url
    assert httpx.post(url).status_code == 401
    assert httpx.post(url, headers={"authorization": f"Bearer {TOKEN}"}).status_code == 202
    assert httpx.post(url, headers={"cookie": f"orthosis_token={TOKEN}"}).status_code == 202
    assert httpx.post(url + f"?token={TOKEN}").status_code == 202


def test_wrong_logins_are_slowed_down_with_429_and_the_right_token_never_is(token_srv: ServerThread) -> None:
    limiter = token_srv.app.state.auth_limiter
    right = {"authorization": f"Bearer {TOKEN}"}
    with httpx.Client(base_url=token_srv.url) as client:
        codes = [client.post("/api/login", json={"token": f"guess-{i}"}).status_code for i in range(limiter.burst + 5)]
        assert codes[: limiter.burst] == [401] * limiter.burst
        assert set(codes[limiter.burst :]) == {429}
        r = client.post("/api/login", json={"token": "one-more-guess"})
        assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1
        assert "try again" in r.json()["detail"]
        assert client.get("/api/status", headers={"authorization": "Bearer wrong"}).status_code == 429
        # The right token is compared first: never refused while the address waits.
        assert client.post("/api/login", json={"token": TOKEN}).status_code == 200
        assert client.get("/api/status", headers=right).status_code == 200
        assert client.post("/api/estop", headers=right).status_code == 202
        # A guesser cannot pick the address its guesses count on.
        spoofed = [
            client.get("/api/status", headers={"authorization": "Bearer w", "x-forwarded-for": f"10.0.0.{i}"})
            for i in range(3)
        ]
        assert {r.status_code for r in spoofed} == {429}
        # The e-stop listener keeps its own buckets (its own process), and the e-stop is
        # never refused to a client with the right token.
        # One connection for the guesses, as for the server's above: a new client for each
        # (httpx.post) took over a second apiece beside two CPU-bound programs, as long as
        # the bucket takes to refill one guess, and no guess was ever refused.
        with httpx.Client() as guesser:
            listener = [
                guesser.post(token_srv.estop_url, headers={"authorization": f"Bearer wrong-{i}"}).status_code
                for i in range(limiter.burst + 2)
            ]
        # (The bucket refills at 1 a second: on a slow machine one late guess may be a 401.)
        assert listener[: limiter.burst] == [401] * limiter.burst and 429 in listener[limiter.burst :]
        assert httpx.post(token_srv.estop_url, headers=right).status_code == 202
    # Requests without a token are not counted and still get their 401.
    assert httpx.get(token_srv.url + "/api/status").status_code == 401


def test_a_guesser_beside_the_therapist_never_gets_the_right_token_refused(token_srv: ServerThread) -> None:
    """The issue's reproduction: a wrong-token guesser at 20 requests/s, right-token e-stops and stops meanwhile."""
    stop_guessing = threading.Event()

    def guess() -> None:
        with httpx.Client(base_url=token_srv.url) as guesser:
            i = 0
            while not stop_guessing.is_set():
                guesser.post("/api/estop", headers={"authorization": f"Bearer guess-{i}"})
                i += 1
                time.sleep(0.05)

    thread = threading.Thread(target=guess)
    thread.start()
    right = {"authorization": f"Bearer {TOKEN}"}
    try:
        time.sleep(1.0)  # the bucket is empty by now
        with httpx.Client(base_url=token_srv.url, headers=right) as therapist:
            codes = []
            for _ in range(20):
                codes.append(therapist.post("/api/estop").status_code)
                codes.append(therapist.get("/api/status").status_code)
                codes.append(therapist.post("/api/sessions/999999/stop").status_code)
                time.sleep(0.02)
    finally:
        stop_guessing.set()
        thread.join()
    assert 429 not in codes, codes
    assert set(codes) <= {200, 202, 404, 409}, codes


def _wait(url: str, states: tuple[str, ...], timeout_s: float = 20.0) -> dict[str, object]:
    deadline = time.monotonic() + timeout_s
    while True:
        status: dict[str, object] = httpx.get(url + "/api/status").json()
        if status["state"] in states:
            return status
        assert time.monotonic() < deadline, status
        time.sleep(0.02)


@pytest.mark.parametrize("in_process", [True, False], ids=["loop-in-process", "loop-in-thread"])
def test_the_listener_stops_the_running_loop(tmp_path_factory: pytest.TempPathFactory, in_process: bool) -> None:
    db = tmp_path_factory.mktemp("stop") / "orthosis.sqlite3"
    with ServerThread(Settings(db_path=db, viewer=False, loop_in_process=in_process)) as srv:
        subject = httpx.post(srv.url + "/api/subjects", json={"code": "E1", "body_mass_kg": 60, "height_m": 1.7})
        hold = {"kind": "hold", "angle_rad": -1.0, "duration_s": 60}
        body = {"subject_id": subject.json()["id"], "trajectory": hold, "safety": STALL_TOLERANT_SAFETY}
        assert httpx.post(srv.estop_url).status_code == 202  # pressed while idle: no later session is stopped
        session = httpx.post(srv.url + "/api/sessions", json=body, timeout=30).json()
        _wait(srv.url, ("running",))
        time.sleep(0.3)
        assert _wait(srv.url, ("running",))["session_id"] == session["id"]
        answer = httpx.post(srv.estop_url).json()
        assert answer["id"] == session["id"]
        assert _wait(srv.url, ("estopped",))["reason"] == "e-stop (operator, e-stop port)"
        events = httpx.get(f"{srv.url}/api/sessions/{session['id']}/events").json()
        assert [e["reason"] for e in events if e["kind"] == "estop"] == ["e-stop (operator, e-stop port)"]
        assert httpx.get(f"{srv.url}/api/sessions/{session['id']}").json()["status"] == "estopped"
