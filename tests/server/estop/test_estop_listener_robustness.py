"""Nobody can take the e-stop port away: hostile heads get an answer, a dead or hung listener comes back.

Real parts: the app on loopback (``ServerThread``), its e-stop listener in its own
process, raw TCP connections for what no HTTP client would send. The parser is also
fuzzed in-process with hypothesis (``benchmarks/estop_attack.py`` sends 100,000
mutated heads to the real port).
"""

from __future__ import annotations

import os
import random
import signal
import socket
import time

import httpx
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.estop.listener import EstopListener, parse_head
from server.http.origin_policy import HostOriginPolicy
from testbed.servers import ServerThread

KILLERS = [
    b"POST //[x/api/estop HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n",
    b"POST /api/estop HTTP/1.1\r\nHost: 127.0.0.1\r\nOrigin: http://[x\r\n\r\n",
    "POST /api/estop HTTP/1.1\r\nHost: localhost:\u00b2\r\n\r\n".encode("latin-1"),
]
"""Heads that each ended the listener's loop for good (found by fuzzing its parser)."""

VALID = b"POST /api/estop HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"


def raw(port: int, head: bytes, timeout_s: float = 2.0) -> bytes:
    """Send ``head`` on a new connection; everything answered before the listener closed it."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as sock:
        sock.sendall(head)
        chunks = []
        while True:
            try:
                data = sock.recv(4096)
            except (ConnectionResetError, TimeoutError):
                break
            if not data:
                break
            chunks.append(data)
    return b"".join(chunks)


def estop_port(srv: ServerThread) -> int:
    port = srv.app.state.estop_listener.port
    assert isinstance(port, int)
    return port


def test_each_head_that_killed_the_listener_gets_a_400_and_the_next_estop_is_accepted(srv: ServerThread) -> None:
    port = estop_port(srv)
    for head in KILLERS:
        answer = raw(port, head)
        assert answer.startswith(b"HTTP/1.1 400 "), (head, answer)
        assert b'"detail"' in answer
        ok = raw(port, VALID)
        assert ok.startswith(b"HTTP/1.1 202 "), (head, ok)


def test_a_flood_of_mutated_heads_leaves_the_listener_answering(srv: ServerThread) -> None:
    port = estop_port(srv)
    rng = random.Random(20)
    for _ in range(300):
        head = bytearray(VALID[:-4])
        for _ in range(rng.randint(1, 6)):
            i = rng.randrange(len(head))
            action = rng.random()
            if action < 0.4:
                head[i] = rng.randrange(256)
            elif action < 0.7:
                head.insert(i, rng.choice(b"[]:%@/\\\x00\xb2\xff \t"))
            else:
                del head[i]
        answer = raw(port, bytes(head) + b"\r\n\r\n")
        assert answer == b"" or answer.startswith(b"HTTP/1.1 "), answer[:80]
    assert raw(port, VALID).startswith(b"HTTP/1.1 202 ")


class _Idle:
    """A target with no session: what the listener stops when nothing runs."""

    def estop(self, reason: str = "") -> int | None:
        return None

    def state(self) -> str:
        return "idle"


LISTENER = EstopListener(
    _Idle(),
    host="127.0.0.1",
    port=0,
    policy=HostOriginPolicy.build("127.0.0.1", 8000),
    token="a-token",
)


@settings(max_examples=2000, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300))
def test_any_head_gets_an_answer_without_raising(head: bytes) -> None:
    status, body, _ = LISTENER.answer(head, "127.0.0.1")
    assert status in (202, 204, 400, 401, 403, 404, 405, 429)
    assert body is None or isinstance(body, dict)


@settings(max_examples=2000, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(["POST", "OPTIONS", "GET", "post"]),
    st.text(alphabet=st.characters(min_codepoint=0, max_codepoint=0x3000), max_size=40),
    st.text(alphabet=st.characters(min_codepoint=0, max_codepoint=0x3000), max_size=40),
    st.text(alphabet=st.characters(min_codepoint=0, max_codepoint=0x3000), max_size=40),
)
def test_any_target_host_and_origin_get_an_answer(method: str, target: str, host: str, origin: str) -> None:
    text = f"{method} /{target} HTTP/1.1\r\nHost: {host}\r\nOrigin: {origin}"
    head = text.encode("utf-8", "surrogatepass")
    status, _, _ = LISTENER.answer(head, "127.0.0.1")
    assert 200 <= status < 500
    assert parse_head(head) is None or status != 500


def listener_pid(srv: ServerThread) -> int:
    process = srv.app.state.estop_listener._process
    assert process is not None and process.pid is not None
    return int(process.pid)


def wait_restarted(srv: ServerThread, restarts: int, timeout_s: float = 5.0) -> tuple[float, dict[str, object]]:
    """Seconds until ``/api/health`` counts ``restarts`` and the port accepts an e-stop again."""
    t0 = time.monotonic()
    while True:
        health = httpx.get(srv.url + "/api/health").json()["estop_listener"]
        if health["restarts"] >= restarts and health["state"] == "up":
            try:
                if raw(estop_port(srv), VALID, timeout_s=0.5).startswith(b"HTTP/1.1 202 "):
                    return time.monotonic() - t0, health
            except OSError:
                pass
        assert time.monotonic() - t0 < timeout_s, health
        time.sleep(0.02)


def test_a_killed_listener_is_restarted_on_its_port_and_health_says_so(srv: ServerThread) -> None:
    before = httpx.get(srv.url + "/api/health").json()["estop_listener"]
    assert before["state"] == "up"
    port = estop_port(srv)
    os.kill(listener_pid(srv), signal.SIGKILL)
    elapsed_s, health = wait_restarted(srv, before["restarts"] + 1)
    assert estop_port(srv) == port
    assert "ended" in str(health["last_problem"])
    print(f"restarted and answering {elapsed_s:.2f} s after the kill")
    assert elapsed_s < 2.0  # spawning a process takes its time: 0.5 s on a quiet machine


def test_a_hung_listener_is_killed_and_restarted(srv: ServerThread) -> None:
    before = httpx.get(srv.url + "/api/health").json()["estop_listener"]
    os.kill(listener_pid(srv), signal.SIGSTOP)  # alive, port open, never answering
    _, health = wait_restarted(srv, before["restarts"] + 1)
    assert "hung" in str(health["last_problem"])
