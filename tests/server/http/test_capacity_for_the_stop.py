"""Heavy work never holds up the stop, and is queued within bounds.

The issue's reproductions against the real app on loopback (``ServerThread``) with a
real SQLite file: sixteen concurrent session reports of a long session while a session
runs (Stop answered after 5.45 s before), and 200 identification requests for one
session (all accepted before: half an hour of CPU queued).
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from sessions.store import SessionStore
from testbed.servers import ServerThread
from testbed.synthetic import synthetic_block
from tests.support.api_client import wait_idle
from tests.support.runtime import STALL_TOLERANT_SAFETY

LONG_SAMPLES = 120_000  # two minutes at 1 kHz


@pytest.fixture(scope="module")
def subject_id(client: httpx.Client) -> int:
    r = client.post("/api/subjects", json={"code": "CAP1", "body_mass_kg": 70, "height_m": 1.75})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


@pytest.fixture(scope="module")
def long_session(srv: ServerThread, subject_id: int) -> int:
    """A finished two-minute tracking session in the server's database."""
    store = srv.state("store")
    assert isinstance(store, SessionStore)
    sid = store.create_session(subject_id, {"kind": "tracking"}, trajectory_kind="sine", backend="sim", period_s=0.001)
    for start in range(0, LONG_SAMPLES, 20_000):
        store.append_samples(sid, [tuple(row) for row in synthetic_block(start, 20_000).tolist()])
    store.finish_session(sid, "completed", "exercise completed")
    return sid


def test_stop_answers_at_once_while_sixteen_reports_are_asked_for(
    client: httpx.Client, subject_id: int, long_session: int
) -> None:
    body = {
        "subject_id": subject_id,
        "trajectory": {"kind": "hold", "angle_rad": -1.0, "duration_s": 60},
        "safety": STALL_TOLERANT_SAFETY,
    }
    r = client.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    running = int(r.json()["id"])
    started = threading.Barrier(17)

    def report() -> httpx.Response:
        with httpx.Client(base_url=str(client.base_url), timeout=120.0) as c:
            started.wait()
            return c.get(f"/api/sessions/{long_session}/report.pdf")

    with ThreadPoolExecutor(16) as pool:
        futures = [pool.submit(report) for _ in range(16)]
        started.wait()
        time.sleep(0.3)  # the reports are being made
        t0 = time.monotonic()
        stop = client.post(f"/api/sessions/{running}/stop")
        stop_s = time.monotonic() - t0
        answers = [f.result() for f in futures]
    wait_idle(client)
    assert stop.status_code == 202, stop.text
    assert stop_s < 0.5, f"Stop answered after {stop_s:.2f} s"
    codes = [a.status_code for a in answers]
    assert set(codes) <= {200, 429}, codes
    assert 429 in codes and 200 in codes
    refused = next(a for a in answers if a.status_code == 429)
    assert int(refused.headers["retry-after"]) >= 1 and "try again" in refused.json()["detail"]
    assert all(a.content.startswith(b"%PDF") for a in answers if a.status_code == 200)


def test_one_identification_per_session_is_queued_and_the_rest_wait(client: httpx.Client, long_session: int) -> None:
    # The delay told: the queue is tested here, not the delay's estimate (a fit per delay tried).
    told = {"actuator_delay_ticks": 0}
    answers = [client.post(f"/api/sessions/{long_session}/identifications", json=told) for _ in range(200)]
    accepted = [a for a in answers if a.status_code == 202]
    refused = [a for a in answers if a.status_code == 429]
    assert len(accepted) + len(refused) == 200, {a.status_code for a in answers}
    # One queued; another only once it has ended (a fit of two minutes takes seconds).
    assert 1 <= len(accepted) <= 3, len(accepted)
    assert "already queued or running" in refused[0].json()["detail"]
    assert int(refused[0].headers["retry-after"]) >= 1
