"""The database's disk fills up; a 1-hour session's start is validated quickly.

The disk is a real 32 MiB tmpfs (:mod:`tests.support.disk`) holding the server's
database, filled to the last byte: writes then answer 507 (never 500), starts are
refused with 507 before anything is written, and a session running when the disk
fills ends faulted with the real reason in its row, also after a restart.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from server.settings import Settings
from testbed.servers import ServerThread
from tests.support.disk import fill, small_disk
from tests.support.runtime import STALL_TOLERANT_SAFETY

HOLD = {"kind": "hold", "angle_rad": -1.0, "duration_s": 600}
HOUR = {"kind": "sine", "centre_rad": -0.8, "amplitude_rad": 0.6, "period_s": 2.0, "duration_s": 3600}


@pytest.fixture
def disk(tmp_path: Path) -> Iterator[Path]:
    with small_disk(tmp_path / "disk", size_mib=32) as mounted:
        yield mounted


def _wait(client: httpx.Client, states: tuple[str, ...], timeout_s: float = 20.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        status: dict[str, Any] = client.get("/api/status").json()
        if status["state"] in states:
            return status
        assert time.monotonic() < deadline, status
        time.sleep(0.05)


def _subject(client: httpx.Client, code: str) -> int:
    r = client.post("/api/subjects", json={"code": code, "body_mass_kg": 60, "height_m": 1.7})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def test_writes_on_a_full_disk_answer_507_and_starts_are_refused(disk: Path) -> None:
    with ServerThread(Settings(db_path=disk / "orthosis.sqlite3", viewer=False)) as srv:
        client = httpx.Client(base_url=srv.url, timeout=10.0)
        subject_id = _subject(client, "S0")
        filler = fill(disk)
        codes = []
        for i in range(3000):  # until the WAL must grow
            r = client.post(
                "/api/subjects", json={"code": f"F{i}", "body_mass_kg": 60, "height_m": 1.7, "notes": "n" * 1500}
            )
            codes.append(r.status_code)
            if r.status_code != 201:
                break
        assert codes[-1] == 507, codes[-5:]
        assert "full" in r.json()["detail"]
        r = client.post("/api/sessions", json={"subject_id": subject_id, "trajectory": HOLD})
        assert r.status_code == 507 and "cannot start a session" in r.json()["detail"]
        assert client.get("/api/sessions").json()["total"] == 0  # nothing half-written
        assert client.get(f"/api/subjects/{subject_id}").status_code == 200  # reading still works
        filler.unlink()
        r = client.post(
            "/api/sessions", json={"subject_id": subject_id, "trajectory": HOLD, "safety": STALL_TOLERANT_SAFETY}
        )
        assert r.status_code == 201, r.text
        client.post("/api/estop")
        _wait(client, ("estopped", "faulted", "idle"))


def test_a_session_running_when_the_disk_fills_keeps_the_reason(disk: Path) -> None:
    db = disk / "orthosis.sqlite3"
    with ServerThread(Settings(db_path=db, viewer=False)) as srv:
        client = httpx.Client(base_url=srv.url, timeout=10.0)
        subject_id = _subject(client, "S1")
        body = {"subject_id": subject_id, "trajectory": HOLD, "safety": STALL_TOLERANT_SAFETY}
        r = client.post("/api/sessions", json=body)
        assert r.status_code == 201, r.text
        session_id = r.json()["id"]
        _wait(client, ("running",))
        fill(disk)
        status = _wait(client, ("faulted",), timeout_s=60.0)
        assert "full" in status["reason"], status
        row = client.get(f"/api/sessions/{session_id}").json()
        assert row["status"] == "faulted"
        assert "database or disk is full" in row["reason"], row["reason"]
        r = client.post("/api/sessions", json=body)
        assert r.status_code == 507, r.text
    with ServerThread(Settings(db_path=db, viewer=False)) as again:  # a restart keeps it
        row = httpx.get(f"{again.url}/api/sessions/{session_id}").json()
        assert row["status"] == "faulted" and "database or disk is full" in row["reason"]


def test_a_one_hour_start_is_validated_well_within_200_ms(tmp_path: Path) -> None:
    with ServerThread(Settings(db_path=tmp_path / "orthosis.sqlite3", viewer=False)) as srv:
        client = httpx.Client(base_url=srv.url, timeout=10.0)
        subject_id = _subject(client, "H1")
        r = client.post(
            "/api/sessions", json={"subject_id": subject_id, "trajectory": HOLD, "safety": STALL_TOLERANT_SAFETY}
        )
        assert r.status_code == 201, r.text
        _wait(client, ("running",))
        # The service checks the whole request, then answers 409 (a session runs): the
        # time of that answer is the time of the validation, without starting anything.
        hour = {"subject_id": subject_id, "trajectory": HOUR, "safety": STALL_TOLERANT_SAFETY}
        times_s = []
        for _ in range(5):
            t0 = time.perf_counter()
            r = client.post("/api/sessions", json=hour)
            times_s.append(time.perf_counter() - t0)
            assert r.status_code == 409 and "running" in r.json()["detail"], r.text
        bad = {**hour, "trajectory": {**HOUR, "amplitude_rad": 1.5}}
        assert client.post("/api/sessions", json=bad).status_code == 422  # the check does run
        # The best of five: a stall of the shared machine does not decide it.
        assert min(times_s) < 0.2, times_s
        client.post("/api/estop")
        _wait(client, ("estopped", "faulted", "idle"))
