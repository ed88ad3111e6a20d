"""A device's server uploading to a real PostgreSQL, and the clinic station serving it.

Real parts: two device servers (uvicorn on loopback, their own SQLite files), a station
server on the same clinic database, a PostgreSQL server the tests started.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from server.settings import Settings
from sessions import SessionStore
from testbed.postgres import PASSWORD, PgCluster
from testbed.servers import ServerThread
from tests.support.api_client import wait_identified, wait_idle
from tests.support.clinic import record_sessions, wait_for
from tests.support.runtime import STALL_TOLERANT_SAFETY


def device_settings(db: Path, clinic_url: str) -> Settings:
    return Settings(db_path=db, viewer=False, clinic_url=clinic_url)


def uploaded(client: httpx.Client) -> dict[str, Any] | None:
    status = client.get("/api/clinic").json()
    return status if status["pending_total"] == 0 and status["state"] == "idle" else None


@pytest.fixture(scope="module")
def clinic(pg_cluster: PgCluster) -> str:
    return pg_cluster.url(pg_cluster.new_database())


@pytest.fixture(scope="module")
def device(tmp_path_factory: pytest.TempPathFactory, clinic: str) -> Iterator[httpx.Client]:
    db = tmp_path_factory.mktemp("device-a") / "orthosis.sqlite3"
    with SessionStore(db) as store:
        subject = store.create_subject("P-100", body_mass_kg=72.0, height_m=1.8)
        record_sessions(store, subject.id, 3, 5_000)
    with ServerThread(device_settings(db, clinic)) as srv, httpx.Client(base_url=srv.url, timeout=10) as client:
        wait_for(lambda: uploaded(client), what="the first upload")
        yield client


@pytest.fixture(scope="module")
def station(device: httpx.Client, clinic: str) -> Iterator[httpx.Client]:
    with ServerThread(Settings(store_url=clinic, viewer=False)) as srv, httpx.Client(base_url=srv.url, timeout=10) as c:
        yield c


def test_device_status_names_no_password(device: httpx.Client, clinic: str, caplog: pytest.LogCaptureFixture) -> None:
    status = device.get("/api/clinic").json()
    assert status["mode"] == "device" and status["configured"]
    assert status["uploaded"]["session"] == 3 and status["uploaded"]["subject_edit"] >= 5
    assert status["target"].startswith("orthosis@127.0.0.1:")
    for text in (device.get("/api/clinic").text, device.get("/api/status").text, device.get("/api/health").text):
        assert PASSWORD not in text and clinic not in text


def test_a_session_run_on_the_device_reaches_the_station(device: httpx.Client, station: httpx.Client) -> None:
    subject = device.get("/api/subjects").json()[0]
    body = {
        "subject_id": subject["id"],
        "trajectory": {"kind": "hold", "angle_rad": -0.8, "duration_s": 1.5},
        "safety": STALL_TOLERANT_SAFETY,
    }
    r = device.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    session_uuid = r.json()["uuid"]
    wait_for(lambda: device.get("/api/status").json()["state"] in ("idle", "faulted"), what="the session's end")
    wait_for(lambda: uploaded(device), what="its upload")
    items = station.get("/api/sessions", params={"limit": 100}).json()["items"]
    mine = [s for s in items if s["uuid"] == session_uuid]
    assert len(mine) == 1
    local = device.get(f"/api/sessions/{r.json()['id']}").json()
    assert mine[0]["summary"]["n_samples"] == local["summary"]["n_samples"] > 0
    assert mine[0]["subject_code"] == "P-100"


def test_station_serves_history_with_device_filter(device: httpx.Client, station: httpx.Client) -> None:
    device_id = device.get("/api/clinic").json()["device_id"]
    assert station.get("/api/clinic").json() == {**station.get("/api/clinic").json(), "mode": "station", "devices": 1}
    devices = station.get("/api/clinic/devices").json()
    assert [d["device_id"] for d in devices] == [device_id]
    listed = station.get("/api/sessions", params={"device_id": device_id}).json()
    assert listed["total"] == devices[0]["sessions"] >= 3
    other = "00000000-0000-4000-8000-000000000000"
    assert station.get("/api/sessions", params={"device_id": other}).json()["total"] == 0
    bad = station.get("/api/sessions", params={"device_id": "not-a-uuid"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["query", "device_id"]
    first = listed["items"][-1]
    plot = station.get(f"/api/sessions/{first['id']}/samples", params={"points": 400}).json()
    assert plot["source_samples"] == 5_000
    csv = station.get(f"/api/sessions/{first['id']}/export.csv").text
    assert len([line for line in csv.splitlines() if not line.startswith("#")]) == 5_001
    points = station.get(f"/api/subjects/{first['subject_id']}/progress").json()["points"]
    assert len(points) == listed["total"] and points[0]["uuid"] == first["uuid"]
    assert points[0]["device_id"] == device_id and points[0]["rom_rad"] > 0


def test_station_refuses_sessions_and_device_writes(station: httpx.Client) -> None:
    subject = station.get("/api/subjects").json()[0]
    r = station.post("/api/sessions", json={"subject_id": subject["id"]})
    assert r.status_code == 503 and "review station" in r.json()["detail"]
    session = station.get("/api/sessions").json()["items"][0]
    for answer in (
        station.delete(f"/api/subjects/{subject['id']}"),
        station.put("/api/device", json={"motor_id": 3}),
    ):
        assert answer.status_code == 503, answer.text
    identify = station.post(f"/api/sessions/{session['id']}/identifications", json={})
    assert identify.status_code == 503, identify.text
    assert "identified on the device that recorded it" in identify.json()["detail"]
    assert station.get(f"/api/sessions/{session['id']}/identifications").json() == []
    assert station.get(f"/api/sessions/{session['id']}").status_code == 200


def test_patient_edited_at_the_station_reaches_the_device(device: httpx.Client, station: httpx.Client) -> None:
    subject = station.get("/api/subjects").json()[0]
    r = station.patch(f"/api/subjects/{subject['id']}", json={"notes": "seen by the lead"})
    assert r.status_code == 200, r.text
    created = station.post("/api/subjects", json={"code": "P-200", "body_mass_kg": 65, "height_m": 1.6})
    assert created.status_code == 201, created.text
    assert station.post("/api/subjects", json={"code": "p-200", "body_mass_kg": 60, "height_m": 1.7}).status_code == 409

    def synced() -> bool:
        subjects = {s["code"]: s for s in device.get("/api/subjects").json()}
        return "P-200" in subjects and subjects["P-100"]["notes"] == "seen by the lead"

    wait_for(synced, what="the pull of the station's edits")


def test_no_clinic_configured(tmp_path: Path) -> None:
    with ServerThread(Settings(db_path=tmp_path / "db.sqlite3", viewer=False)) as srv:
        assert httpx.get(srv.url + "/api/clinic").json()["mode"] == "local"
        assert httpx.get(srv.url + "/api/clinic/conflicts").status_code == 404


def test_unreachable_clinic_says_so_without_credentials(
    tmp_path: Path, pg_cluster: PgCluster, caplog: pytest.LogCaptureFixture
) -> None:
    url = pg_cluster.url("no_such_database")
    with SessionStore(tmp_path / "db.sqlite3") as store:
        record_sessions(store, None, 1, 1_000)
    caplog.set_level(logging.INFO)
    with ServerThread(device_settings(tmp_path / "db.sqlite3", url)) as srv, httpx.Client(base_url=srv.url) as c:
        status = wait_for(lambda: (s := c.get("/api/clinic").json())["state"] == "offline" and s, what="offline")
        assert status["pending"]["session"] == 1 and "no_such_database" in status["last_error"]
        assert PASSWORD not in c.get("/api/clinic").text
        conflicts = c.get("/api/clinic/conflicts")
        assert conflicts.status_code == 503 and PASSWORD not in conflicts.text
    assert PASSWORD not in caplog.text and "no_such_database" in caplog.text


def test_station_works_with_the_limited_role_of_the_readme(
    device: httpx.Client, clinic: str, pg_cluster: PgCluster
) -> None:
    from sessions.clinic.station import StationStore, resolve_clinic_conflict

    dbname = clinic.rsplit("/", 1)[1]
    role = f"station_{dbname}"
    pg_cluster.admin(f"CREATE ROLE {role} LOGIN PASSWORD 'station-pw'")
    for grant in (
        f"GRANT SELECT ON ALL TABLES IN SCHEMA public TO {role}",
        f"GRANT INSERT, UPDATE ON subjects, subject_history, session_notes, session_note_history TO {role}",
        f"GRANT UPDATE ON sessions, identifications, subject_models TO {role}",
        f"GRANT INSERT, UPDATE ON protocols, protocol_history TO {role}",
        f"GRANT USAGE ON ALL SEQUENCES IN SCHEMA public TO {role}",
    ):
        pg_cluster.admin(grant, dbname)
    url = f"postgresql://{role}:station-pw@127.0.0.1:{pg_cluster.port}/{dbname}"
    store = StationStore(url)
    try:
        assert store.queries.count_sessions() >= 3
        created = store.create_subject("P-300", body_mass_kg=70.0, height_m=1.7)
        assert store.update_subject(created.id, notes="limited role").notes == "limited role"
        session_id = store.queries.list_sessions(limit=1)[0].id
        assert store.save_notes(session_id, note="limited role", pain_nrs=2).pain_nrs == 2
        assert store.create_protocol("Limited", {}, subject_id=created.id).name == "Limited"
        with pytest.raises(LookupError):
            resolve_clinic_conflict(url, str(created.uuid), "merge", None)  # not in conflict: 404
    finally:
        store.close()


def test_the_default_server_needs_no_psycopg(tmp_path: Path) -> None:
    """Without the clinic extra the server starts, records and answers /api/clinic (psycopg blocked)."""
    import subprocess
    import sys

    from tests.support import REPO_ROOT

    script = f"""
import sys
sys.modules["psycopg"] = None  # import psycopg now raises ImportError
import httpx
from pathlib import Path
from server.settings import Settings
from testbed.servers import ServerThread
with ServerThread(Settings(db_path=Path({str(tmp_path / "db.sqlite3")!r}), viewer=False)) as srv:
    assert httpx.get(srv.url + "/api/clinic").json()["mode"] == "local"
    body = {{"code": "N1", "body_mass_kg": 60, "height_m": 1.7}}
    assert httpx.post(srv.url + "/api/subjects", json=body).status_code == 201
assert "psycopg" not in [m for m in sys.modules if sys.modules[m] is not None]
print("ok")
"""
    done = subprocess.run([sys.executable, "-c", script], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]
    refused = subprocess.run(
        [sys.executable, "-c", "import sys; sys.modules['psycopg'] = None; from orthosis.cli import main;"
         f" sys.exit(main(['serve', '--db', {str(tmp_path / 'x.sqlite3')!r}, '--clinic', 'postgresql://']))"],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert refused.returncode == 2 and "pip install 'knee-orthosis[clinic]'" in refused.stderr


def test_station_refused_at_start_without_credentials_in_the_message(tmp_path: Path, pg_cluster: PgCluster) -> None:
    from tests.support.servers import run_server_expecting_refusal

    url = f"postgresql://orthosis:wrong-{PASSWORD}@127.0.0.1:{pg_cluster.port}/postgres"
    done = run_server_expecting_refusal(tmp_path / "unused.sqlite3", "--store", url)
    assert done.returncode == 2
    assert "cannot serve the clinic database" in done.stderr and "password authentication failed" in done.stderr
    assert PASSWORD not in done.stderr + done.stdout


def test_notes_are_written_on_either_side_and_reach_the_other(device: httpx.Client, station: httpx.Client) -> None:
    local = device.get("/api/sessions", params={"limit": 100}).json()["items"][-1]
    written = {"note": "knee warm", "borg_cr10": 3.5, "pain_nrs": 1, "therapist_initials": "AB"}
    assert device.put(f"/api/sessions/{local['id']}/notes", json=written).status_code == 200
    wait_for(lambda: uploaded(device), what="the notes' upload")
    (remote,) = [
        s for s in station.get("/api/sessions", params={"limit": 100}).json()["items"] if s["uuid"] == local["uuid"]
    ]
    url = f"/api/sessions/{remote['id']}/notes"
    shown = station.get(url).json()
    assert {k: shown[k] for k in written} == written and shown["updated_at"]

    bad = station.put(url, json={**written, "pain_nrs": 11})
    assert bad.status_code == 422 and "pain_nrs" in bad.text
    assert station.put("/api/sessions/999999/notes", json=written).status_code == 404
    assert station.get(url).json()["pain_nrs"] == 1  # nothing written by the refused ones

    edited = {**written, "pain_nrs": 4, "therapist_initials": "CD"}
    r = station.put(url, json=edited)
    assert r.status_code == 200 and r.json()["pain_nrs"] == 4
    back = wait_for(
        lambda: (n := device.get(f"/api/sessions/{local['id']}/notes").json())["pain_nrs"] == 4 and n,
        what="the station's edit on the device",
    )
    assert {k: back[k] for k in written} == edited


def test_a_protocol_saved_on_the_device_is_shown_by_the_station(device: httpx.Client, station: httpx.Client) -> None:
    r = device.post("/api/protocols", json={"name": "Warm-up", "description": "shared by all"})
    assert r.status_code == 201, r.text
    made = r.json()
    assert made["uuid"]
    wait_for(lambda: uploaded(device), what="the protocol's upload")
    shown = [p for p in station.get("/api/protocols").json() if p["uuid"] == made["uuid"]]
    assert [(p["name"], p["description"], p["subject_id"]) for p in shown] == [("Warm-up", "shared by all", None)]
    assert station.get(f"/api/protocols/{shown[0]['id']}").json()["settings"] == made["settings"]


def device_protocols(device: httpx.Client, name: str) -> list[dict[str, object]]:
    return [p for p in device.get("/api/protocols").json() if p["name"] == name]


def test_a_protocol_written_at_the_station_reaches_the_device(device: httpx.Client, station: httpx.Client) -> None:
    settings = {"trajectory": {"kind": "sine", "duration_s": 30}}
    r = station.post("/api/protocols", json={"name": "Station plan", "settings": settings})
    assert r.status_code == 201, r.text
    made = r.json()
    mine = wait_for(lambda: device_protocols(device, "Station plan"), what="the station's protocol on the device")
    assert [(p["uuid"], p["settings"]) for p in mine] == [(made["uuid"], settings)]
    assert station.post("/api/protocols", json={"name": " ", "settings": settings}).status_code == 422

    changed = station.patch(f"/api/protocols/{made['id']}", json={"description": "5 sets"})
    assert changed.status_code == 200 and changed.json()["description"] == "5 sets"
    wait_for(
        lambda: [p["description"] for p in device_protocols(device, "Station plan")] == ["5 sets"],
        what="the station's change on the device",
    )
    assert station.delete(f"/api/protocols/{made['id']}").status_code == 204
    assert [p for p in station.get("/api/protocols").json() if p["uuid"] == made["uuid"]] == []
    wait_for(lambda: not device_protocols(device, "Station plan"), what="the deletion on the device")


def test_the_station_shows_a_patients_model_history_and_passive_dynamics_from_the_device(
    device: httpx.Client, station: httpx.Client
) -> None:
    subject = device.post("/api/subjects", json={"code": "PD-1", "body_mass_kg": 58, "height_m": 1.72}).json()
    quick = {"hold_s": 0.3, "min_release_s": 1.5, "max_release_s": 6.0, "rest_s": 0.2, "max_lift_speed_rad_s": 3.0}
    body = {"subject_id": subject["id"], "trials": 1, "min_move_time_s": 0.6, "safety": STALL_TOLERANT_SAFETY, **quick}
    r = device.post("/api/pendulum-tests", json=body)
    assert r.status_code == 201, r.text
    test = r.json()
    wait_idle(device)
    run = device.post(f"/api/pendulum-tests/{test['id']}/identifications", json={"scale": "hold"}).json()
    run = wait_identified(device, run["id"])
    assert run["status"] == "done", run["reason"]
    assert device.post(f"/api/identifications/{run['id']}/accept").status_code == 200
    wait_for(lambda: uploaded(device), what="the upload of the test, its identification and the model")
    on_station = next(s for s in station.get("/api/subjects").json() if s["code"] == "PD-1")
    versions = station.get(f"/api/subjects/{on_station['id']}/models").json()
    local_versions = device.get(f"/api/subjects/{subject['id']}/models").json()
    assert [(v["version"], v["provenance"], v["current"]) for v in versions] == [
        (v["version"], v["provenance"], v["current"]) for v in local_versions
    ]
    assert versions[-1]["plant"]["K"] == pytest.approx(local_versions[-1]["plant"]["K"])
    series = station.get(f"/api/subjects/{on_station['id']}/passive-dynamics").json()["series"]
    local_series = device.get(f"/api/subjects/{subject['id']}/passive-dynamics").json()["series"]
    assert len(series) == len(local_series) == 1
    for name in ("K", "B"):
        assert series[0][name] == pytest.approx(local_series[0][name]), name
