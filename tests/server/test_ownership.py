"""One server owns a database: a second one is refused by name, or shows the history read-only."""

from __future__ import annotations

import errno
import socket
import subprocess
import time
from pathlib import Path

import httpx
import pytest

from sessions.store import SessionStore
from testbed.servers import clean_env, free_port
from tests.support import REPO_ROOT
from tests.support.runtime import STALL_TOLERANT_SAFETY
from tests.support.servers import run_server_expecting_refusal, serve_command, start_server, stop, wait_healthy

SUBJECT = {"code": "OWN01", "body_mass_kg": 70, "height_m": 1.75}


def test_a_second_server_is_refused_or_read_only_and_the_live_session_is_untouched(tmp_path: Path) -> None:
    db = tmp_path / "orthosis.sqlite3"
    first, url = start_server(db)
    try:
        with httpx.Client(base_url=url, timeout=10) as c:
            subject = c.post("/api/subjects", json=SUBJECT).json()
            body = {"subject_id": subject["id"], "trajectory": {"kind": "sine", "duration_s": 600}}
            body["safety"] = STALL_TOLERANT_SAFETY
            session = c.post("/api/sessions", json=body).json()
            assert session["status"] == "running"

            refused = run_server_expecting_refusal(db)
            assert refused.returncode == 2
            assert f"pid {first.pid}" in refused.stderr and "--read-only" in refused.stderr
            assert "Traceback" not in refused.stderr

            second, second_url = start_server(db, "--read-only")
            try:
                with httpx.Client(base_url=second_url, timeout=10) as ro:
                    assert ro.get("/api/health").json()["read_only"] is True
                    assert ro.get("/api/status").json()["read_only"] is True
                    listed = ro.get("/api/sessions").json()["items"]
                    assert [s["id"] for s in listed] == [session["id"]] and listed[0]["status"] == "running"
                    refusal = ro.post("/api/sessions", json=body)
                    assert refusal.status_code == 503 and "read-only" in refusal.json()["detail"]
                    assert ro.post("/api/subjects", json={**SUBJECT, "code": "OWN02"}).status_code == 503
            finally:
                stop(second)

            # The session ran through both checks (600 s is longer than any machine takes for them).
            assert c.get("/api/status").json()["state"] == "running"
            assert c.post(f"/api/sessions/{session['id']}/stop").status_code == 202
            deadline = time.monotonic() + 30
            while c.get("/api/status").json()["state"] not in ("idle", "faulted", "estopped"):
                assert time.monotonic() < deadline
                time.sleep(0.2)
    finally:
        stop(first)
    with SessionStore(db) as store:
        info = store.queries.get_session(session["id"])
        assert str(info.status) == "stopped", (info.status, info.reason)
        kinds = [str(e.kind) for e in store.queries.list_events(session["id"])]
        assert "recorder_error" not in kinds


def test_port_in_use_says_which_option_changes_it(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = run_server_expecting_refusal(tmp_path / "orthosis.sqlite3", port=port)
    assert done.returncode == 2
    assert f"port {port}" in done.stderr and "in use" in done.stderr and "--port" in done.stderr
    assert "Traceback" not in done.stderr


def test_the_port_is_the_servers_from_before_its_start_up(tmp_path: Path) -> None:
    # uvicorn bound the port only after the app's start-up (seconds beside CPU-bound
    # programs): another program took it meanwhile, and the server failed with uvicorn's
    # "address already in use" after having started (a fresh-clone run).
    port = free_port()
    proc = subprocess.Popen(
        serve_command(tmp_path / "orthosis.sqlite3", port),
        cwd=REPO_ROOT,
        env=clean_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert first.startswith("orthosis: http://"), first
        with socket.socket() as other, pytest.raises(OSError) as refused:
            other.bind(("127.0.0.1", port))
        assert refused.value.errno == errno.EADDRINUSE
        wait_healthy(proc, f"http://127.0.0.1:{port}")
    finally:
        stop(proc)
