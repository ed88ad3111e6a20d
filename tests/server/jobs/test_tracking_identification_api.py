"""Identifying a subject's leg from a recorded tracking session over REST.

Real parts: the app served by uvicorn on loopback, the real loop on the simulated leg,
a real SQLite file. A short sine session of a subject whose model is known (58 kg,
1.72 m: the paper's subject A) is identified, refused while it runs and when e-stopped,
accepted into a new model version; stored sessions that cannot be identified (too
short, saturated torque) end ``refused`` with the core's reason.

The session that is identified is run by the real loop on virtual time and stored in
the server's database: what is tested is the identification over REST, and its input
is then the same on every machine (how a stall's gap is filled is the loop's tests').
"""

from __future__ import annotations

import time
from typing import Any

import httpx
import numpy as np
import pytest

from control_core.contract import SampleFlag
from control_core.controllers import controller_preset
from control_core.identification import rows_from_simulation
from control_core.planner import plan_run
from control_core.simulate import simulate
from control_core.subject import subject_preset
from control_core.trajectories import FadeIn, Sine
from sessions.store import SessionStore
from testbed.servers import ServerThread
from tests.support.api_client import wait_identified, wait_idle
from tests.support.runtime import STALL_TOLERANT_SAFETY, collect
from tests.support.virtual_loop import runner_for

TRUTH = subject_preset("A").plant().paper_symbols()
SINE = {"kind": "sine", "centre_rad": -0.8, "amplitude_rad": 0.5, "period_s": 1.5, "duration_s": 3.0}


@pytest.fixture(scope="module")
def subject_id(client: httpx.Client) -> int:
    r = client.post("/api/subjects", json={"code": "T01", "body_mass_kg": 58, "height_m": 1.72})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def start_session(client: httpx.Client, subject_id: int, trajectory: dict[str, Any]) -> int:
    body = {"subject_id": subject_id, "controller": {"kind": "pid"}, "trajectory": trajectory}
    r = client.post("/api/sessions", json={**body, "safety": STALL_TOLERANT_SAFETY})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


@pytest.fixture(scope="module")
def tracked(srv: ServerThread, subject_id: int) -> int:
    """A finished sine session of the subject on the simulated leg (the loop on virtual time)."""
    subject = subject_preset("A")
    sine = Sine(**{k: v for k, v in SINE.items() if k != "kind"})
    plan = plan_run(subject, controller_preset("pid"), sine)
    assert plan.initial_angle_rad is not None
    runner = runner_for(plan.run_config, subject.plant(), initial_angle_rad=plan.initial_angle_rad)
    runner.start()
    out = collect(runner)
    assert out.end.data["status"] == "completed", out.end.reason
    rows = [
        tuple(int(v) if i in (0, 11) else float(v) for i, v in enumerate(row))
        for row in zip(*out.samples.values(), strict=True)
    ]
    return stored_tracking(srv, subject_id, rows)


def stored_tracking(srv: ServerThread, subject_id: int, rows: list[tuple[Any, ...]]) -> int:
    """A finished tracking session written into the server's own database."""
    store = srv.state("store")
    assert isinstance(store, SessionStore)
    config = {"kind": "tracking", "subject": subject_preset("A").to_dict()}
    sid = store.create_session(subject_id, config, trajectory_kind="sine", backend="sim", period_s=0.001)
    if rows:
        store.append_samples(sid, rows)
    store.finish_session(sid, "completed", "exercise completed")
    return sid


def test_a_tracking_session_is_identified_and_accepted(client: httpx.Client, subject_id: int, tracked: int) -> None:
    samples = client.get(f"/api/sessions/{tracked}/samples", params={"t0": 0, "t1": 60}).json()
    assert float(np.max(np.diff(samples["t_s"]))) == pytest.approx(0.001)
    r = client.post(f"/api/sessions/{tracked}/identifications")
    assert r.status_code == 202, r.text
    started = r.json()
    assert started["status"] == "running" and started["session_id"] == tracked
    # No delay told: estimated from the session (the simulated leg's torque acts at once).
    assert started["options"] == {"source": "tracking", "scale": "tracking session", "actuator_delay_ticks": None}
    run = wait_identified(client, started["id"])
    assert run["status"] == "done", run["reason"]
    result = run["result"]
    assert result["source"] == "tracking"
    ident = result["identification"]
    assert ident["scale_source"] == "tracking session" and ident["vaf_percent"] > 99.9
    assert (ident["actuator_delay_ticks"], ident["delay_estimated"]) == (0, True)
    params = ident["params"]
    # The core's tolerance for a tracking session (tests/control_core/identification).
    for name in ("J", "tau_g", "B", "K"):
        assert params[name] == pytest.approx(TRUTH[name], rel=0.01), name
    assert params["A"] == pytest.approx(TRUTH["A"], rel=0.03)
    assert params["q_r"] == pytest.approx(TRUTH["q_r"], abs=0.01)
    assert result["current"] == pytest.approx(TRUTH)
    assert result["proposed_overrides"]["inertia_override_kgm2"] == pytest.approx(params["J"])
    assert result["out_of_range"] == []
    listed = client.get(f"/api/sessions/{tracked}/identifications").json()
    assert [x["id"] for x in listed] == [run["id"]]
    accepted = client.post(f"/api/identifications/{run['id']}/accept")
    assert accepted.status_code == 200, accepted.text
    model = accepted.json()["model"]
    assert model["provenance"].startswith(f"identified from tracking session {tracked} on ")
    assert model["source_session_id"] == tracked and model["identification_id"] == run["id"]
    assert accepted.json()["subject"]["plant"]["K"] == pytest.approx(params["K"])
    again = client.post(f"/api/identifications/{run['id']}/accept")
    assert again.status_code == 409 and "accepted already" in again.json()["detail"]
    versions = client.get(f"/api/subjects/{subject_id}/models").json()
    assert [(v["version"], v["current"]) for v in versions][-1] == (model["version"], True)
    assert versions[-1]["provenance"] == model["provenance"]


def test_a_running_then_estopped_session_is_refused_with_the_reason(client: httpx.Client, subject_id: int) -> None:
    sid = start_session(client, subject_id, {"kind": "hold", "angle_rad": -1.0, "duration_s": 30.0})
    running = client.post(f"/api/sessions/{sid}/identifications", json={})
    assert running.status_code == 409 and running.json()["detail"] == (
        f"cannot identify: session {sid} is still running"
    )
    time.sleep(0.5)
    assert client.post("/api/estop").status_code == 202
    wait_idle(client)
    assert client.get(f"/api/sessions/{sid}").json()["status"] == "estopped"
    r = client.post(f"/api/sessions/{sid}/identifications", json={})
    assert r.status_code == 202, r.text
    run = wait_identified(client, r.json()["id"])
    assert run["status"] == "refused"
    assert run["reason"].startswith("cannot identify: the tracking segment was aborted by a safe stop")
    nothing = client.post(f"/api/identifications/{run['id']}/accept")
    assert nothing.status_code == 409 and "refused" in nothing.json()["detail"]


@pytest.fixture(scope="module")
def simulated_rows() -> list[tuple[Any, ...]]:
    """A 3 s sine on the simulated subject A, as the loop records it."""
    traj = FadeIn(Sine(centre_rad=-0.8, amplitude_rad=0.5, period_s=1.5, duration_s=3.0), start_angle_rad=-0.8)
    return rows_from_simulation(simulate(subject_preset("A").plant(), controller_preset("pid"), traj))


def test_data_that_cannot_be_identified_end_refused_with_the_core_reason(
    srv: ServerThread, client: httpx.Client, subject_id: int, simulated_rows: list[tuple[Any, ...]]
) -> None:
    saturated = [
        (*row[:-1], int(row[-1]) | (int(SampleFlag.TORQUE_SATURATED) if 1000 <= i < 1010 else 0))
        for i, row in enumerate(simulated_rows)
    ]
    cases = {
        "is too short: 0 samples": [],
        "is too short: 150 samples": simulated_rows[:150],
        "torque saturated in the tracking segment": saturated,
    }
    for expected, rows in cases.items():
        sid = stored_tracking(srv, subject_id, rows)
        r = client.post(f"/api/sessions/{sid}/identifications", json={})
        assert r.status_code == 202, (expected, r.text)
        run = wait_identified(client, r.json()["id"])
        assert run["status"] == "refused", (expected, run)
        assert run["reason"].startswith("cannot identify: ") and expected in run["reason"], (expected, run["reason"])
        assert run["result"] == {}


def test_bad_requests_name_the_field_or_the_reason(srv: ServerThread, client: httpx.Client, subject_id: int) -> None:
    store = srv.state("store")
    assert isinstance(store, SessionStore)
    config = {"kind": "pendulum", "subject": subject_preset("A").to_dict()}
    pendulum = store.create_session(subject_id, config, trajectory_kind="pendulum", backend="sim", period_s=0.001)
    store.finish_session(pendulum, "completed", "exercise completed")
    r = client.post(f"/api/sessions/{pendulum}/identifications", json={})
    assert r.status_code == 409
    assert (
        f"is a pendulum test: identify it with POST /api/pendulum-tests/{pendulum}/identifications"
        in (r.json()["detail"])
    )
    assert client.post("/api/sessions/99999/identifications", json={}).status_code == 404
    assert client.get("/api/sessions/99999/identifications").status_code == 404
    for body, field in (({"actuator_delay_ticks": -1}, "actuator_delay_ticks"), ({"scale": "hold"}, "scale")):
        bad = client.post(f"/api/sessions/{pendulum}/identifications", json=body)
        assert bad.status_code == 422, bad.text
        assert bad.json()["detail"][0]["loc"] == ["body", field]
    assert client.get(f"/api/sessions/{pendulum}/identifications").json() == []
