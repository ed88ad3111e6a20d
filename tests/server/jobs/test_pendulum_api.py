"""The pendulum test over REST: the real app (uvicorn on loopback), the real loop, real SQLite.

A test on the simulated leg from start to accepted model, the refusals (bad fields,
an e-stopped test, traces that cannot be identified) and, on ``can-emulated``, the
same protocol through the CAN driver and the emulated motor.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from control_core.contract import SampleFlag
from control_core.pendulum.marking import PHASE_MASK, PHASE_SHIFT
from control_core.pendulum.protocol import PendulumPhase, PendulumProtocol
from control_core.pendulum.simulate import PendulumSimConfig, simulate_pendulum
from control_core.reflex import SPASTIC_REFLEX
from control_core.subject import subject_preset
from server.settings import Settings
from sessions.store import SessionStore
from testbed.servers import ServerThread
from tests.support.api_client import wait_identified, wait_idle
from tests.support.runtime import STALL_TOLERANT_SAFETY

QUICK: dict[str, Any] = {
    "hold_s": 0.3,
    "min_release_s": 1.5,
    "max_release_s": 6.0,
    "rest_s": 0.2,
    "max_lift_speed_rad_s": 3.0,
    "min_move_time_s": 0.6,
    "safety": STALL_TOLERANT_SAFETY,
}


@pytest.fixture(scope="module")
def subject_id(client: httpx.Client) -> int:
    r = client.post("/api/subjects", json={"code": "P01", "body_mass_kg": 58, "height_m": 1.72})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def loc_of(r: httpx.Response) -> list[Any]:
    assert r.status_code == 422, r.text
    return list(r.json()["detail"][0]["loc"])


def test_bad_requests_name_their_field(client: httpx.Client, subject_id: int) -> None:
    assert loc_of(client.post("/api/pendulum-tests", json={"subject_id": subject_id, "trials": 11})) == [
        "body",
        "trials",
    ]
    low = client.post("/api/pendulum-tests", json={"subject_id": subject_id, "start_angle_rad": -1.45})
    assert loc_of(low) == ["body", "start_angle_rad"]
    assert "resting angle" in low.json()["detail"][0]["msg"]
    assert loc_of(client.post("/api/pendulum-tests", json={"subject_id": subject_id, "wearer": "grumpy"}))[-1] == (
        "wearer"
    )
    assert loc_of(client.post("/api/pendulum-tests", json={"subject_id": subject_id, "drops": 3}))[-1] == "drops"
    order = client.post("/api/pendulum-tests", json={"subject_id": subject_id, "min_release_s": 8, "max_release_s": 5})
    assert loc_of(order) == ["body", "min_release_s"]
    assert client.post("/api/pendulum-tests", json={"subject_id": 999}).status_code == 404
    assert client.get("/api/status").json()["session_id"] is None


def test_a_test_is_identified_accepted_and_the_next_session_runs_with_the_new_model(
    client: httpx.Client, subject_id: int
) -> None:
    r = client.post("/api/pendulum-tests", json={"subject_id": subject_id, "trials": 2, **QUICK})
    assert r.status_code == 201, r.text
    session = r.json()
    sid = session["id"]
    assert session["trajectory_kind"] == "pendulum" and session["config"]["kind"] == "pendulum"
    assert session["config"]["model"]["provenance"] == "anthropometric"
    assert session["config"]["pendulum"]["trials"] == 2
    # While it runs: no identification, no limit changes (the protocol sets them).
    assert client.post(f"/api/pendulum-tests/{sid}/identifications", json={}).status_code == 409
    limits = client.patch(f"/api/sessions/{sid}/limits", json={"safety": {"velocity_limit_rad_s": 9}})
    assert limits.status_code == 409 and "pendulum test" in limits.json()["detail"]
    wait_idle(client)
    assert client.get(f"/api/sessions/{sid}").json()["status"] == "completed"
    trials = client.get(f"/api/pendulum-tests/{sid}/trials").json()["trials"]
    assert [t["trial"] for t in trials] == [1, 2]
    assert [t["indices"]["r2"] for t in trials] == pytest.approx([1.4, 1.4], abs=0.05)
    assert len(trials[0]["t_s"]) == len(trials[0]["q_rad"]) <= 800
    events = client.get(f"/api/sessions/{sid}/events").json()
    assert [
        e["data"]["trial"] for e in events if e["kind"] == "protocol_phase" and e["data"]["phase"] == "release"
    ] == [
        1,
        2,
    ]
    r = client.post(f"/api/pendulum-tests/{sid}/identifications", json={"scale": "hold"})
    assert r.status_code == 202, r.text
    run = wait_identified(client, r.json()["id"])
    assert run["status"] == "done", run["reason"]
    result = run["result"]
    truth = subject_preset("A").plant().paper_symbols()
    params = result["identification"]["params"]
    for name in ("J", "tau_g", "B", "K"):
        assert params[name] == pytest.approx(truth[name], rel=0.05), name
    assert result["identification"]["scale_source"] == "known-torque segment"
    assert result["current"]["K"] == pytest.approx(truth["K"])
    assert [c["trial"] for c in result["fit"]] == [1, 2]
    measured, model = np.array(trials[0]["q_rad"]), np.array(result["fit"][0]["q_rad"])
    n = min(len(measured), len(model))
    assert np.max(np.abs(measured[:n] - model[:n])) < 0.05
    accepted = client.post(f"/api/identifications/{run['id']}/accept")
    assert accepted.status_code == 200, accepted.text
    model_v2 = accepted.json()["model"]
    assert model_v2["version"] == 2
    assert model_v2["provenance"].startswith(f"identified from session {sid} on ")
    assert accepted.json()["subject"]["plant"]["K"] == pytest.approx(params["K"])
    assert client.post(f"/api/identifications/{run['id']}/accept").status_code == 409
    versions = client.get(f"/api/subjects/{subject_id}/models").json()
    assert [(v["version"], v["current"]) for v in versions] == [(1, False), (2, True)]
    assert versions[0]["provenance"] == "anthropometric"
    series = client.get(f"/api/subjects/{subject_id}/passive-dynamics").json()["series"]
    (point,) = [p for p in series if p["session_id"] == sid]
    assert point["accepted"] and point["r2"] == pytest.approx(1.4, abs=0.05)
    assert point["K"] == pytest.approx(params["K"]) and point["B"] == pytest.approx(params["B"])
    # The same measures in the patient's progress, as series of its passive dynamics, per degree.
    extra = {s["key"]: s for s in client.get(f"/api/subjects/{subject_id}/progress").json()["extra_series"]}
    stiffness, damping = extra["stiffness_nm_per_deg"], extra["damping_nm_s_per_deg"]
    assert "r2" in extra and stiffness["group"] == "passive_dynamics"
    assert (stiffness["unit"], damping["unit"]) == ("N·m/°", "N·m·s/°")
    at = [p["value"] for p in stiffness["points"] if p["session_id"] == sid]
    assert at == [pytest.approx(params["K"] * math.pi / 180)]
    # With the fit's 95 % interval, in the same unit.
    se_k = run["result"]["identification"]["std_errors"]["K"]
    assert point["half_widths_95"]["K"] == pytest.approx(1.96 * se_k)
    halves = [p["half_width_95"] for p in stiffness["points"] if p["session_id"] == sid]
    assert halves == [pytest.approx(1.96 * se_k * math.pi / 180)]
    # The next session records the model it runs with: the identified one.
    body = {"subject_id": subject_id, "trajectory": {"kind": "hold", "angle_rad": -1.3, "duration_s": 0.2}}
    nxt = client.post("/api/sessions", json={**body, "safety": STALL_TOLERANT_SAFETY})
    assert nxt.status_code == 201, nxt.text
    assert nxt.json()["config"]["model"]["version"] == 2
    assert nxt.json()["config"]["model"]["provenance"] == model_v2["provenance"]
    wait_idle(client)


def test_an_estopped_test_cannot_be_identified(client: httpx.Client, subject_id: int) -> None:
    r = client.post("/api/pendulum-tests", json={"subject_id": subject_id, "trials": 1, **QUICK})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    deadline = time.monotonic() + 10.0
    while (client.get("/api/status").json()["flags"] & PHASE_MASK) >> PHASE_SHIFT != PendulumPhase.RELEASE:
        assert time.monotonic() < deadline, "the release was not reached"
        time.sleep(0.01)
    assert client.post("/api/estop").status_code == 202
    wait_idle(client)
    assert client.get(f"/api/sessions/{sid}").json()["status"] == "estopped"
    refused = client.post(f"/api/pendulum-tests/{sid}/identifications", json={})
    assert refused.status_code == 409
    assert refused.json()["detail"].startswith("cannot identify: the test was e-stopped")


def _stored_test(srv: ServerThread, subject_id: int, rows: list[tuple[Any, ...]], protocol: PendulumProtocol) -> int:
    """A finished pendulum session written into the server's own database."""
    store = srv.state("store")
    assert isinstance(store, SessionStore)
    config = {"kind": "pendulum", "pendulum": protocol.to_dict(), "subject": subject_preset("A").to_dict()}
    sid = store.create_session(subject_id, config, trajectory_kind="pendulum", backend="sim", period_s=0.001)
    store.append_samples(sid, rows)
    store.finish_session(sid, "completed", "exercise completed")
    return sid


def test_traces_that_cannot_be_identified_are_refused_with_the_reason(
    srv: ServerThread, client: httpx.Client, subject_id: int
) -> None:
    protocol = PendulumProtocol(trials=1, hold_s=0.5, min_release_s=2.0, max_release_s=5.0)
    rec = simulate_pendulum(protocol, PendulumSimConfig(plant=subject_preset("A").plant()))
    release = rec.phase == PendulumPhase.RELEASE
    cases: dict[str, tuple[Any, PendulumProtocol]] = {}
    flat = {k: v.copy() for k, v in rec.columns.items()}
    flat["q_rad"][release] = flat["q_rad"][release][0]
    flat["qd_rad_s"][release] = 0.0
    cases["flat"] = (flat, protocol)
    saturated = {k: v.copy() for k, v in rec.columns.items()}
    saturated["flags"][rec.phase == PendulumPhase.HOLD] |= int(SampleFlag.TORQUE_SATURATED)
    cases["saturated"] = (saturated, protocol)
    # A mechanical stop at -2.0 rad holds the swing there: the trace is cut by the range.
    cut = {k: v.copy() for k, v in rec.columns.items()}
    cut["q_rad"] = np.maximum(cut["q_rad"], -2.0)
    cases["cut short by the range-of-motion limit"] = (cut, replace(protocol, swing_min_rad=-2.0))
    for expected, (cols, proto) in cases.items():
        rows = list(zip(*(cols[name].tolist() for name in rec.columns), strict=True))
        sid = _stored_test(srv, subject_id, rows, proto)
        r = client.post(f"/api/pendulum-tests/{sid}/identifications", json={})
        assert r.status_code == 422, (expected, r.text)
        msg = r.json()["detail"][0]["msg"]
        assert msg.startswith("cannot identify: ") and expected in msg, (expected, msg)
        assert client.get(f"/api/pendulum-tests/{sid}/identifications").json() == []
    # A tracking session of its own (the test does not lean on another test's session).
    store = srv.state("store")
    assert isinstance(store, SessionStore)
    other = store.create_session(subject_id, {"kind": "hold"}, trajectory_kind="hold", backend="sim", period_s=0.001)
    store.finish_session(other, "completed", "exercise completed")
    assert client.post(f"/api/pendulum-tests/{other}/identifications", json={}).status_code == 409
    assert client.get("/api/identifications/99999").status_code == 404


def test_a_spastic_swing_braked_before_it_reverses_is_identified_with_its_reflex(
    srv: ServerThread, client: httpx.Client, subject_id: int
) -> None:
    # The reflex brakes the swing before it passes its rest: no direction reversal. The
    # request's check took the passive model's rule (one reversal) and refused it, even
    # with "reflex": true, though the reflex model fits it.
    protocol = PendulumProtocol(trials=1)
    plant = subject_preset("A").plant()
    rec = simulate_pendulum(protocol, PendulumSimConfig(plant=plant, reflex=SPASTIC_REFLEX))
    rows = list(zip(*(rec.columns[name].tolist() for name in rec.columns), strict=True))
    sid = _stored_test(srv, subject_id, rows, protocol)
    passive = client.post(f"/api/pendulum-tests/{sid}/identifications", json={"reflex": False})
    assert passive.status_code == 422
    assert "0 direction reversal" in passive.json()["detail"][0]["msg"]
    r = client.post(f"/api/pendulum-tests/{sid}/identifications", json={"reflex": True})
    assert r.status_code == 202, r.text
    done = wait_identified(client, r.json()["id"])
    assert done["status"] == "done", done
    assert done["result"]["reflex_fitted"]
    params = done["result"]["identification"]["params"]
    assert params["K"] == pytest.approx(plant.stiffness_nm_rad, rel=0.05)
    assert params["reflex_gain"] == pytest.approx(SPASTIC_REFLEX.gain_nm_s_rad, rel=0.05)
    # Not told which model: the passive one is refused by its own check, the reflex one fits.
    auto = client.post(f"/api/pendulum-tests/{sid}/identifications", json={})
    assert auto.status_code == 202, auto.text
    assert wait_identified(client, auto.json()["id"])["result"]["reflex_fitted"]


@pytest.fixture(scope="module")
def can_client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    db: Path = tmp_path_factory.mktemp("pendulum-can") / "orthosis.sqlite3"
    settings = Settings(db_path=db, viewer=False, backend="can-emulated", demo_subjects=True)
    with ServerThread(settings) as server, httpx.Client(base_url=server.url, timeout=30.0) as c:
        yield c


@pytest.mark.realtime
@pytest.mark.flaky(reruns=1)
def test_the_protocol_runs_on_can_emulated(can_client: httpx.Client) -> None:
    """The protocol end to end through the real driver, bus and emulated motor, in real time.

    Its identification is not judged here: a recording's gaps depend on the machine. The
    identification of stored tests is tested above, and its accuracy on the emulated
    motor is measured by ``benchmarks/identification.py``.
    """
    subject = next(s for s in can_client.get("/api/subjects").json() if s["code"] == "A")
    r = can_client.post("/api/pendulum-tests", json={"subject_id": subject["id"], "trials": 1, **QUICK})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert r.json()["backend"] == "can-emulated" and "device" in r.json()["config"]
    wait_idle(can_client)
    session = can_client.get(f"/api/sessions/{sid}").json()
    assert session["status"] == "completed", session["reason"]
    (trial,) = can_client.get(f"/api/pendulum-tests/{sid}/trials").json()["trials"]
    assert trial["indices"]["r2"] == pytest.approx(1.4, abs=0.05)
