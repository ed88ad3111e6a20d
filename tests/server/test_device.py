"""The device profile, zeroing, the read-only check and CAN traces, on the real app with ``can-emulated``.

One server on the emulated AK motor (the real CAN driver on python-can's virtual bus)
for the module, writing a CAN trace per session. Each test leaves the profile as it
found it.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import httpx
import pytest

from server.settings import Settings
from testbed.servers import ServerThread
from tests.support.runtime import STALL_TOLERANT_SAFETY

HOLD = {"kind": "hold", "angle_rad": -1.2, "duration_s": 1.0}


@pytest.fixture(scope="module")
def trace_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("traces")


@pytest.fixture(scope="module")
def server_settings(trace_dir: Path) -> dict[str, Any]:
    return {"viewer": False, "backend": "can-emulated", "can_trace_dir": trace_dir}


@pytest.fixture(scope="module")
def subject_id(client: httpx.Client) -> int:
    r = client.post("/api/subjects", json={"code": "D01", "body_mass_kg": 58, "height_m": 1.72})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


@pytest.fixture(autouse=True)
def default_profile(client: httpx.Client) -> Iterator[None]:
    before = client.get("/api/device").json()["profile"]
    yield
    fields = {k: v for k, v in before.items() if k != "zeroed_at"}
    assert client.put("/api/device", json=fields).status_code == 200


def _session(client: httpx.Client, subject_id: int, **body: Any) -> dict[str, Any]:
    body = {"subject_id": subject_id, "trajectory": HOLD, "safety": STALL_TOLERANT_SAFETY, **body}
    r = client.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    session: dict[str, Any] = r.json()
    deadline = time.monotonic() + 30.0
    while client.get("/api/status").json()["state"] not in ("idle", "faulted", "estopped"):
        assert time.monotonic() < deadline, "the session did not end"
        time.sleep(0.05)
    got: dict[str, Any] = client.get(f"/api/sessions/{session['id']}").json()
    return got


def test_the_profile_is_shown_and_edited(client: httpx.Client) -> None:
    device = client.get("/api/device").json()
    assert device["backend"] == "can-emulated"
    assert device["profile"]["motor_model"] == "AK80-9"
    assert set(device["models"]["AK80-9"]) >= {"current", "V2.0", "V1.1"}
    assert device["torque_capacity_nm"] == pytest.approx(18.0)
    r = client.put("/api/device", json={"direction": -1, "torque_scale": 1.5, "firmware": "V2.0"})
    assert r.status_code == 200, r.text
    changed = client.get("/api/device").json()
    assert changed["profile"]["direction"] == -1
    assert changed["profile"]["firmware"] == "V2.0"
    assert changed["torque_capacity_nm"] == pytest.approx(27.0)


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"direction": 0}, "direction"),
        ({"direction": True}, "direction"),
        ({"torque_scale": 0.0}, "torque_scale"),
        ({"motor_model": "AK99-1"}, "motor_model"),
        ({"motor_model": "AK60-6", "firmware": "V1.1"}, "firmware"),
        ({"angle_offset_rad": 100.0}, "angle_offset_rad"),
        ({"motor_id": 0}, "motor_id"),
        ({"colour": "red"}, "colour"),
    ],
)
def test_a_bad_profile_answers_422_naming_the_field(client: httpx.Client, body: dict[str, Any], field: str) -> None:
    before = client.get("/api/device").json()["profile"]
    r = client.put("/api/device", json=body)
    assert r.status_code == 422, r.text
    assert field in r.text
    assert client.get("/api/device").json()["profile"] == before, "a refused change was half-written"


def test_an_ak60_6_session_runs_at_the_smaller_limit_and_says_so(client: httpx.Client, subject_id: int) -> None:
    assert client.put("/api/device", json={"motor_model": "AK60-6"}).status_code == 200
    assert client.get("/api/device").json()["torque_capacity_nm"] == pytest.approx(15.0)
    session = _session(client, subject_id)
    assert session["status"] == "completed", session
    config = session["config"]
    assert config["torque_limit_nm"] == pytest.approx(15.0)
    assert config["torque_limits_nm"]["actuator"] == pytest.approx(15.0)
    assert config["torque_limits_nm"]["subject"] == pytest.approx(18.0)
    assert config["device"]["motor_model"] == "AK60-6"
    # The preview's assistance check counts the motor's limit too: at "Full" (F 18 N m) it
    # said 18 N m were available where the AK60-6 gives 15.
    swing = {"kind": "sine", "subject_id": subject_id, "points": 50, "force_limit_nm": "18"}
    assistance = client.get("/api/trajectories/preview", params=swing).json()["assistance"]
    assert assistance["available_nm"] == pytest.approx(15.0)


def test_each_session_writes_a_trace_that_can_be_downloaded(
    client: httpx.Client, subject_id: int, trace_dir: Path
) -> None:
    session = _session(client, subject_id)
    r = client.get(f"/api/sessions/{session['id']}/trace")
    assert r.status_code == 200, r.text
    assert "attachment" in r.headers["content-disposition"]
    files = list(trace_dir.glob(f"*{session['id']}*"))
    assert len(files) == 1
    messages = list(can.LogReader(str(files[0])))
    assert len(messages) > 1000
    stamps = [m.timestamp for m in messages]
    assert stamps == sorted(stamps), "the trace is not in timestamp order"
    assert r.content == files[0].read_bytes()


def _motor_processes() -> dict[int, list[int]]:
    """The emulated motors' processes below this one: pid -> its ancestors up to this process."""
    found: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            command = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"control_core.actuators.can.motor_process" not in command:
            continue
        chain, pid = [], int(entry.name)
        while pid not in (0, 1, os.getpid()):
            try:
                pid = int((Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except OSError:
                break
            chain.append(pid)
        if pid == os.getpid():
            found[int(entry.name)] = chain
    return found


def test_a_session_runs_its_emulated_motor_in_a_process_of_its_own(
    client: httpx.Client, subject_id: int, srv: ServerThread
) -> None:
    """Not a thread of the control process: a real motor's answers do not wait for the loop's interpreter."""
    hold = {**HOLD, "duration_s": 30.0}
    r = client.post(
        "/api/sessions", json={"subject_id": subject_id, "trajectory": hold, "safety": STALL_TOLERANT_SAFETY}
    )
    assert r.status_code == 201, r.text
    while (client.get("/api/status").json().get("t_s") or 0) < 0.3:
        time.sleep(0.05)
    motors = _motor_processes()
    assert len(motors) == 1, motors
    ((motor, chain),) = motors.items()
    assert len(chain) == 2, "the motor is not the control process's child"  # motor -> control process -> here
    os.kill(motor, signal.SIGKILL)  # the motor cut off mid-session
    deadline = time.monotonic() + 15.0
    while client.get("/api/status").json()["state"] not in ("idle", "faulted", "estopped"):
        assert time.monotonic() < deadline, "the session did not end"
        time.sleep(0.05)
    session = client.get(f"/api/sessions/{r.json()['id']}").json()
    assert session["status"] == "faulted", session
    assert "bus closed" in session["reason"], session["reason"]
    assert _motor_processes() == {}


def test_a_session_without_a_trace_answers_404(client: httpx.Client) -> None:
    assert client.get("/api/sessions/999999/trace").status_code == 404


def test_zeroing_stores_the_pose_as_the_offset(client: httpx.Client) -> None:
    r = client.post("/api/device/zero", json={"pose_rad": -1.0})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["angle_rad"] == pytest.approx(-1.0, abs=2e-3)
    profile = client.get("/api/device").json()["profile"]
    assert profile["angle_offset_rad"] == pytest.approx(-1.0)
    assert profile["zeroed_at"]
    assert client.post("/api/device/zero", json={"pose_rad": "nan"}).status_code == 422


def test_the_hardware_check_reads_without_torque(client: httpx.Client) -> None:
    r = client.post("/api/device/check", json={"seconds": 0.5})
    assert r.status_code == 202, r.text
    deadline = time.monotonic() + 10.0
    while (status := client.get("/api/device/check").json())["running"]:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    assert status["error"] == ""
    assert status["n_readings"] >= 20
    # The emulated motor shares the process with the check: a reply delayed by a machine
    # stall makes a reading stale, so the motor's answers are looked for among the last ones.
    fresh = [r for r in status["readings"] if r["fresh"]]
    assert len(fresh) >= len(status["readings"]) // 2, status["readings"]
    assert all(r["error_code"] == 0 and r["temperature_c"] is not None for r in fresh), fresh
    assert client.post("/api/device/check", json={"seconds": 1000}).status_code == 422


def test_a_model_and_id_given_at_start_up_go_into_the_profile(tmp_path: Path) -> None:
    settings = Settings(
        db_path=tmp_path / "o.sqlite3",
        viewer=False,
        backend="can-emulated",
        can_options=(("model", "AK70-10"), ("motor_id", 3)),
    )
    with ServerThread(settings) as server, httpx.Client(base_url=server.url, timeout=10.0) as http:
        profile = http.get("/api/device").json()["profile"]
    assert (profile["motor_model"], profile["motor_id"]) == ("AK70-10", 3)
