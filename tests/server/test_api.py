"""The real app under uvicorn on a loopback port: REST flow, telemetry, 409/422/404, e-stop.

One server (no 3D view) for the whole module; each test leaves it idle.
"""

from __future__ import annotations

import asyncio
import json
import sqlite3
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import websockets

from control_core.contract import SAMPLE_FIELDS, SampleFlag
from testbed.servers import ServerThread
from tests.support.runtime import STALL_TOLERANT_SAFETY

SINE = {"kind": "sine", "centre_rad": -0.8, "amplitude_rad": 0.6, "period_s": 1.0, "duration_s": 20}
"""A shared test machine can stall the loop for tens of ms; these tests are about the server."""


@pytest.fixture(scope="module")
def subject_id(client: httpx.Client) -> int:
    r = client.post("/api/subjects", json={"code": "S01", "body_mass_kg": 58, "height_m": 1.72})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def wait_state(client: httpx.Client, states: tuple[str, ...], timeout_s: float = 10.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        status = client.get("/api/status").json()
        if status["state"] in states:
            return status
        assert time.monotonic() < deadline, f"state stayed {status['state']}"
        time.sleep(0.01)


@pytest.fixture(autouse=True)
def leave_idle(client: httpx.Client) -> Iterator[None]:
    yield
    if client.get("/api/status").json()["state"] in ("running", "stopping"):
        client.post("/api/estop")
    wait_state(client, ("idle", "faulted", "estopped"))


def start(client: httpx.Client, subject_id: int, **body: Any) -> dict[str, Any]:
    body = {"subject_id": subject_id, "trajectory": SINE, "safety": STALL_TOLERANT_SAFETY, **body}
    r = client.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    return r.json()  # type: ignore[no-any-return]


async def count_telemetry(url: str, seconds: float) -> tuple[int, list[dict[str, Any]]]:
    messages: list[dict[str, Any]] = []
    async with websockets.connect(url) as ws:
        first = json.loads(await ws.recv())
        messages.append(first)
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            messages.append(json.loads(await asyncio.wait_for(ws.recv(), 1.0)))
    states = [m for m in messages if m["type"] == "state"]
    return len(states), messages


def test_health_and_page(client: httpx.Client) -> None:
    assert client.get("/api/health").json()["ok"] is True
    assert client.get("/api/presets").json()["backends"] == ["can", "can-emulated", "sim"]
    assert client.get("/openapi.json").status_code == 200
    contract = client.get("/api/contract").json()
    assert [f["name"] for f in contract["sample_fields"]] == list(SAMPLE_FIELDS)
    assert contract["flags"]["SAFE_STOP"] == int(SampleFlag.SAFE_STOP)


def test_full_flow(srv: ServerThread, client: httpx.Client, subject_id: int, tmp_path: Path) -> None:
    session = start(client, subject_id, controller={"kind": "apsmc"})
    assert session["status"] == "running" and session["controller"] == "apsmc"
    sid = session["id"]
    n_states, messages = asyncio.run(count_telemetry(srv.ws_url + "/ws/telemetry", 1.0))
    assert n_states >= 25, f"{n_states} telemetry messages in 1 s"
    live = [m for m in messages if m["type"] == "state" and m["state"] == "running"]
    assert live and all(m["session_id"] == sid for m in live)
    assert {"q_rad", "q_des_rad", "tau_nm", "kp", "rmse_rad"} <= set(live[-1])
    status = client.get("/api/status").json()
    assert status["state"] == "running" and status["timing"]["ticks"] > 0
    assert status["rmse_rad"] is not None and status["rmse_rad"] < 0.2

    r = client.post(f"/api/sessions/{sid}/stop")
    assert r.status_code == 202
    wait_state(client, ("idle",))
    info = client.get(f"/api/sessions/{sid}").json()
    assert info["status"] == "stopped" and info["reason"] == "stopped by operator"
    assert info["summary"]["n_samples"] > 1000 and info["summary"]["rmse_rad"] is not None
    listed = client.get("/api/sessions", params={"subject_id": subject_id}).json()
    assert sid in [s["id"] for s in listed["items"]] and listed["total"] >= 1
    kinds = [e["kind"] for e in client.get(f"/api/sessions/{sid}/events").json()]
    assert kinds[0] == "start" and "stop" in kinds and kinds[-1] == "end"
    samples = client.get(f"/api/sessions/{sid}/samples", params={"points": 200}).json()
    assert 0 < len(samples["t_s"]) <= 200 and len(samples["q_rad"]) == len(samples["t_s"])
    window = client.get(f"/api/sessions/{sid}/samples", params={"t0": 0.5, "t1": 0.6}).json()
    assert len(window["t_s"]) == 101 and window["decimated"] is False
    csv = client.get(f"/api/sessions/{sid}/export.csv")
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    lines = [line for line in csv.text.strip().splitlines() if not line.startswith("#")]  # metadata first
    assert lines[0].startswith("tick,t_s,q_des_rad,q_rad") and lines[0].endswith(",error_rad")
    assert len(lines) - 1 == info["summary"]["n_samples"]


def test_double_start_sent_concurrently_answers_409(client: httpx.Client, subject_id: int, srv: ServerThread) -> None:
    barrier = threading.Barrier(2)
    codes: list[int] = []

    def post() -> None:
        with httpx.Client(base_url=srv.url, timeout=10.0) as c:
            barrier.wait()
            body = {"subject_id": subject_id, "trajectory": SINE, "safety": STALL_TOLERANT_SAFETY}
            codes.append(c.post("/api/sessions", json=body).status_code)

    threads = [threading.Thread(target=post) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(codes) == [201, 409]


def _loc(r: httpx.Response) -> list[Any]:
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert "Traceback" not in r.text
    return list(detail[0]["loc"])


def test_bad_bodies_answer_422_naming_the_field(client: httpx.Client, subject_id: int) -> None:
    before = client.get("/api/sessions").json()["total"]
    post = lambda **b: client.post("/api/sessions", json={"subject_id": subject_id, **b})  # noqa: E731
    r = post(trajectory={"kind": "sine", "amplitude_rad": 0.9, "period_s": 2.0})
    assert _loc(r) == ["body", "trajectory", "amplitude_rad"]
    assert "range of motion" in r.json()["detail"][0]["msg"]
    r = post(controller={"kind": "apsmc", "gain_limits": {"kp_min": 500, "kp_max": 100}})
    assert _loc(r) == ["body", "controller", "gain_limits", "kp_min"]
    assert "kp_max" in r.json()["detail"][0]["msg"]
    assert _loc(post(controller={"kind": "lqr"})) == ["body", "controller", "kind"]
    assert _loc(post(trajectory={"kind": "sine", "period_s": -1})) == ["body", "trajectory", "period_s"]
    assert _loc(post(trajectory={"kind": "hold", "amplitude_rad": 0.1})) == ["body", "trajectory", "amplitude_rad"]
    assert _loc(post(safety={"tracking_eror_limit_rad": 1})) == ["body", "safety", "tracking_eror_limit_rad"]
    assert _loc(post(controller={"kp": 10})) == ["body", "controller", "kp"]  # outside the default gain limits
    assert _loc(post(backend="serial")) == ["body", "backend"]
    assert client.post("/api/sessions", json={"subject_id": 999, "trajectory": SINE}).status_code == 404
    r = client.post("/api/subjects", json={"code": "bad name!", "body_mass_kg": 58, "height_m": 1.72})
    assert _loc(r) == ["body", "code"]
    assert client.get("/api/sessions").json()["total"] == before  # nothing half-created
    assert client.get("/api/status").json()["state"] in ("idle", "faulted", "estopped")


def test_a_refused_start_is_kept_as_refused_with_its_reason(client: httpx.Client, subject_id: int) -> None:
    before = client.get("/api/sessions").json()["total"]
    # The simulated leg rests near -1.54 rad: outside this narrower range, so the runner refuses.
    body = {"trajectory": {"kind": "hold", "angle_rad": -0.8, "duration_s": 2}, "safety": {"rom_min_rad": -1.2}}
    r = client.post("/api/sessions", json={"subject_id": subject_id, **body})
    assert r.status_code == 409 and "range of motion" in r.json()["detail"]
    # Nothing is deleted to undo a start: its row, written before the loop ran, is closed refused.
    listed = client.get("/api/sessions").json()
    assert listed["total"] == before + 1
    kept = listed["items"][0]
    assert kept["status"] == "refused" and "range of motion" in kept["reason"], kept
    assert kept["summary"]["n_samples"] == 0
    assert client.get("/api/sessions", params={"status": "refused"}).json()["total"] >= 1
    assert client.get("/api/status").json()["state"] in ("idle", "faulted", "estopped")


def test_missing_things_answer_404(client: httpx.Client) -> None:
    for path in (
        "/api/sessions/9999",
        "/api/sessions/9999/events",
        "/api/subjects/9999",
        "/api/sessions/9999/export.csv",
    ):
        assert client.get(path).status_code == 404, path
    assert client.post("/api/sessions/9999/stop").status_code == 404


def test_estop_ends_the_session_estopped_within_50_ms(client: httpx.Client, subject_id: int) -> None:
    sid = start(client, subject_id)["id"]
    deadline = time.monotonic() + 5
    # "running" comes with t_s None until the loop's first tick has been seen.
    while (status := client.get("/api/status").json())["state"] != "running" or (status["t_s"] or 0.0) < 1.2:
        assert time.monotonic() < deadline, (status, client.get(f"/api/sessions/{sid}/events").json())
        time.sleep(0.02)
    t_post = time.time()
    r = client.post("/api/estop")
    assert r.status_code == 202 and r.json()["id"] == sid
    accepted = r.json()["accepted_wall_time"]
    status = wait_state(client, ("estopped",))
    assert status["reason"] == "e-stop (operator)"
    events = client.get(f"/api/sessions/{sid}/events").json()
    end = next(e for e in events if e["kind"] == "end")
    # The server's part: from taking the request to the motor being off (END is stamped
    # by the control process), on the loop's own real-time clock.
    assert t_post <= accepted < end["wall_time"]
    assert end["wall_time"] - accepted < 0.050, f"END {1000 * (end['wall_time'] - accepted):.1f} ms after acceptance"
    # Seen from the client, the HTTP request adds its own scheduling (the server's web
    # threads have normal priority, and this 2-core machine is shared): a looser bound.
    assert end["wall_time"] - t_post < 0.250, f"END {1000 * (end['wall_time'] - t_post):.1f} ms after the POST"
    assert any(e["kind"] == "estop" for e in events)
    info = client.get(f"/api/sessions/{sid}").json()
    assert info["status"] == "estopped" and info["reason"] == "e-stop (operator)"
    assert client.post("/api/estop").status_code == 202  # idempotent, also when idle


def test_limits_patch_applies_and_is_recorded(client: httpx.Client, subject_id: int) -> None:
    sid = start(client, subject_id)["id"]
    r = client.patch(f"/api/sessions/{sid}/limits", json={"gain_limits": {"kp_max": 800}})
    assert r.status_code == 200, r.text
    r = client.patch(f"/api/sessions/{sid}/limits", json={"gain_limits": {"kd_min": 40}})
    assert _loc(r) == ["body", "gain_limits", "kd_min"]
    r = client.patch(f"/api/sessions/{sid}/limits", json={"safety": {"rom_max_rad": -0.5}})
    assert _loc(r) == ["body", "safety", "rom_max_rad"]  # the running sine goes up to -0.2 rad
    # A request refused in one part changes nothing, not even its valid part.
    both = {"gain_limits": {"kp_max": 600}, "safety": {"rom_max_rad": -0.5}}
    assert _loc(client.patch(f"/api/sessions/{sid}/limits", json=both)) == ["body", "safety", "rom_max_rad"]
    assert (
        client.patch(f"/api/sessions/{sid}/limits", json={"safety": {"tracking_error_limit_rad": 0.7}}).status_code
        == 200
    )
    time.sleep(0.3)
    client.post(f"/api/sessions/{sid}/stop")
    wait_state(client, ("idle",))
    changes = [e for e in client.get(f"/api/sessions/{sid}/events").json() if e["kind"] == "limits_changed"]
    assert len(changes) == 2  # the refused requests recorded nothing
    assert changes[0]["data"]["gain_limits"]["kp_max"] == 800
    assert changes[1]["data"]["safety"]["tracking_error_limit_rad"] == 0.7
    assert client.patch(f"/api/sessions/{sid}/limits", json={"gain_limits": {"kp_max": 700}}).status_code == 409


def test_a_failing_recorder_faults_the_session(srv: ServerThread, client: httpx.Client, subject_id: int) -> None:
    store = srv.state("store")

    def disk_full(*_: Any, **__: Any) -> None:
        raise sqlite3.OperationalError("database or disk is full")

    sid = start(client, subject_id)["id"]
    original = store.write_batch
    store.write_batch = disk_full
    try:
        status = wait_state(client, ("faulted",))
    finally:
        store.write_batch = original
    assert status["reason"].startswith("recorder failed")
    info = client.get(f"/api/sessions/{sid}").json()
    assert info["status"] == "faulted" and "disk is full" in info["reason"]


def test_subject_crud_and_preview(client: httpx.Client) -> None:
    r = client.post(
        "/api/subjects",
        json={"code": "S02", "body_mass_kg": 63, "height_m": 1.8, "plant_overrides": {"stiffness_nm_rad": 4.0}},
    )
    assert r.status_code == 201
    sid = r.json()["id"]
    assert r.json()["plant"]["K"] == 4.0 and r.json()["limits"]["rom_min_rad"] == -1.75
    assert client.post("/api/subjects", json={"code": "s02", "body_mass_kg": 63, "height_m": 1.8}).status_code == 409
    r = client.patch(f"/api/subjects/{sid}", json={"notes": "left knee", "plant_overrides": {"rom_max_rad": -0.3}})
    assert r.status_code == 200 and r.json()["limits"]["rom_max_rad"] == -0.3 and r.json()["notes"] == "left knee"
    r = client.get("/api/trajectories/preview", params={"kind": "sine", "subject_id": sid, "points": 50})
    assert r.status_code == 200 and len(r.json()["q_des_rad"]) == 50
    assert r.json()["ok"] is False and r.json()["error"]["field"] == "amplitude_rad"
    assert client.get("/api/trajectories/preview", params={"kind": "sine", "period_s": 0}).status_code == 422
    assert client.delete(f"/api/subjects/{sid}").status_code == 204
    assert client.get(f"/api/subjects/{sid}").status_code == 404


def test_unexpected_errors_answer_a_short_500(srv: ServerThread, client: httpx.Client) -> None:
    reader = srv.state("store").queries

    def broken(**_: Any) -> None:
        raise RuntimeError("secret internal detail")

    original = reader.list_subjects
    reader.list_subjects = broken
    try:
        r = client.get("/api/subjects")
    finally:
        reader.list_subjects = original
    assert r.status_code == 500
    assert r.json() == {"detail": "internal server error"}
    assert "secret" not in r.text and "Traceback" not in r.text


def test_zeroing_and_the_hardware_check_need_a_motor(client: httpx.Client) -> None:
    for path, body in (("/api/device/zero", {"pose_rad": -1.0}), ("/api/device/check", {"seconds": 1})):
        r = client.post(path, json=body)
        assert r.status_code == 409, r.text
        assert "'sim' backend has no motor" in r.json()["detail"]
    assert client.get("/api/device").json()["profile"]["zeroed_at"] is None


def test_the_torque_fade_in_is_chosen_per_session_and_recorded(client: httpx.Client, subject_id: int) -> None:
    hold = {"kind": "hold", "angle_rad": -1.0, "duration_s": 1.0}
    session = start(client, subject_id, trajectory=hold, authority_fade_s=0.5)
    wait_state(client, ("idle", "faulted"), timeout_s=20.0)
    info = client.get(f"/api/sessions/{session['id']}").json()
    # The session runs with the stall-tolerant limits: only a stall of a quarter second
    # could end it early, and that is a failure, not a skip.
    assert info["status"] == "completed", info["reason"]
    assert info["config"]["authority_fade_s"] == 0.5
    window = client.get(f"/api/sessions/{session['id']}/samples", params={"t0": 0.0, "t1": 0.8}).json()
    ramp = [(t, int(f) & SampleFlag.TORQUE_RAMP != 0) for t, f in zip(window["t_s"], window["flags"], strict=True)]
    assert all(on for t, on in ramp if t < 0.49)
    assert not any(on for t, on in ramp if t > 0.51)
    r = client.post("/api/sessions", json={"subject_id": subject_id, "authority_fade_s": 0})
    assert r.status_code == 422 and "authority_fade_s" in r.text


def test_the_preview_says_whether_the_assistance_can_move_the_patients_leg(client: httpx.Client) -> None:
    # At "Moderate (50 %)" (F 9 N m) a 1 s swing of +-35 deg ran at 20 deg RMSE, unannounced.
    r = client.post("/api/subjects", json={"code": "ASSIST1", "body_mass_kg": 64, "height_m": 1.76})
    sid = r.json()["id"]
    swing = {"kind": "sine", "subject_id": sid, "points": 50}
    weak = client.get("/api/trajectories/preview", params={**swing, "force_limit_nm": "9"}).json()["assistance"]
    assert weak["enough"] is False
    assert weak["available_nm"] == 9.0 and 12.0 < weak["needed_nm"] < 18.0
    full = client.get("/api/trajectories/preview", params={**swing, "force_limit_nm": "18"}).json()["assistance"]
    assert full["enough"] is True and full["needed_nm"] == weak["needed_nm"]
    # Above the subject's torque limit the limit is what the session gets.
    capped = client.get("/api/trajectories/preview", params={**swing, "force_limit_nm": "500"}).json()["assistance"]
    assert capped["available_nm"] == 18.0
    bad = client.get("/api/trajectories/preview", params={**swing, "force_limit_nm": "-1"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"][-1] == "force_limit_nm"
