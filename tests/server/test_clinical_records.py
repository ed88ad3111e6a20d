"""Patients, protocols, notes, progress, reports and the CSV export, over the real app on loopback."""

from __future__ import annotations

import io
import json
from typing import Any

import httpx
import numpy as np
import pypdf
import pypdfium2
import pytest

from sessions.export import read_metadata
from tests.support.api_client import wait_idle
from tests.support.runtime import STALL_TOLERANT_SAFETY

SINE = {"kind": "sine", "centre_rad": -0.8, "amplitude_rad": 0.5, "period_s": 1.0, "duration_s": 2.0}
SETTINGS = {"controller": {"kind": "apsmc", "preset": "default"}, "trajectory": SINE, "safety": STALL_TOLERANT_SAFETY}


def finished(client: httpx.Client, sid: int) -> dict[str, Any]:
    wait_idle(client)
    return client.get(f"/api/sessions/{sid}").json()


@pytest.fixture(scope="module")
def patient(client: httpx.Client) -> dict[str, Any]:
    body = {"code": "P-R01", "body_mass_kg": 70, "height_m": 1.75, "affected_side": "left", "diagnosis": "ACL repair"}
    r = client.post("/api/subjects", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def test_a_patient_has_side_diagnosis_and_last_session(client: httpx.Client, patient: dict[str, Any]) -> None:
    assert (patient["affected_side"], patient["diagnosis"], patient["last_session"]) == ("left", "ACL repair", None)
    r = client.patch(f"/api/subjects/{patient['id']}", json={"affected_side": "both"})
    assert r.status_code == 200 and r.json()["affected_side"] == "both"
    bad = client.patch(f"/api/subjects/{patient['id']}", json={"affected_side": "up"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"][-1] == "affected_side"
    client.patch(f"/api/subjects/{patient['id']}", json={"affected_side": "left"})
    assert [s["code"] for s in client.get("/api/subjects", params={"search": "acl"}).json()] == ["P-R01"]
    assert client.get("/api/subjects", params={"search": "nothing like it"}).json() == []
    assert client.get("/api/subjects", params={"search": "%"}).json() == []  # no wildcard


def test_a_protocol_runs_and_editing_it_never_changes_the_session(
    client: httpx.Client, patient: dict[str, Any]
) -> None:
    r = client.post("/api/protocols", json={"name": "Swing 2 s", "subject_id": patient["id"], "settings": SETTINGS})
    assert r.status_code == 201, r.text
    protocol = r.json()
    shared = client.post("/api/protocols", json={"name": "Shared hold", "settings": {"trajectory": {"kind": "hold"}}})
    assert shared.status_code == 201 and shared.json()["subject_id"] is None
    names = [p["name"] for p in client.get("/api/protocols", params={"subject_id": patient["id"]}).json()]
    assert names == ["Shared hold", "Swing 2 s"]
    too_fast = {"trajectory": {"kind": "sine", "period_s": -1}}
    bad = client.post("/api/protocols", json={"name": "x", "settings": too_fast})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"][-1] == "period_s"
    unknown = client.post("/api/protocols", json={"name": "x", "subject_id": 99999})
    assert unknown.status_code == 422 and unknown.json()["detail"][0]["loc"] == ["body", "subject_id"]

    wait_idle(client)
    r = client.post(f"/api/protocols/{protocol['id']}/start", json={"subject_id": patient["id"]})
    assert r.status_code == 201, r.text
    session = finished(client, r.json()["id"])
    assert session["status"] == "completed"
    assert session["config"]["protocol"] == {"id": protocol["id"], "name": "Swing 2 s"}
    assert session["config"]["trajectory"]["amplitude_rad"] == 0.5
    # Editing the protocol leaves the recorded session as it ran.
    changed = {**SETTINGS, "trajectory": {**SINE, "amplitude_rad": 0.3}}
    r = client.patch(f"/api/protocols/{protocol['id']}", json={"name": "Swing small", "settings": changed})
    assert r.status_code == 200 and r.json()["settings"]["trajectory"]["amplitude_rad"] == 0.3
    again = client.get(f"/api/sessions/{session['id']}").json()
    assert again["config"]["trajectory"]["amplitude_rad"] == 0.5
    assert again["config"]["protocol"]["name"] == "Swing 2 s"
    moved = client.patch(f"/api/protocols/{protocol['id']}", json={"name": "Lost", "subject_id": 99999})
    assert moved.status_code == 422 and moved.json()["detail"][0]["loc"] == ["body", "subject_id"]
    assert client.get(f"/api/protocols/{protocol['id']}").json()["name"] == "Swing small"
    # Repeat: the same request again, for the same patient.
    r = client.post(f"/api/sessions/{session['id']}/repeat")
    assert r.status_code == 201, r.text
    repeat = finished(client, r.json()["id"])
    assert repeat["config"]["request"] == session["config"]["request"]
    assert repeat["config"]["trajectory"] == session["config"]["trajectory"]
    last = client.get(f"/api/subjects/{patient['id']}").json()["last_session"]
    assert last["id"] == repeat["id"] and last["status"] == "completed"
    assert client.delete(f"/api/protocols/{shared.json()['id']}").status_code == 204
    assert client.get(f"/api/protocols/{shared.json()['id']}").status_code == 404


def test_notes_are_kept_and_edited_after_the_session(client: httpx.Client, patient: dict[str, Any]) -> None:
    sid = client.get(f"/api/subjects/{patient['id']}").json()["last_session"]["id"]
    empty = client.get(f"/api/sessions/{sid}/notes").json()
    assert empty["updated_at"] is None and empty["borg_cr10"] is None
    body = {"note": "Tolerated well.", "borg_cr10": 4.5, "pain_nrs": 2, "therapist_initials": "A.K."}
    r = client.put(f"/api/sessions/{sid}/notes", json=body)
    assert r.status_code == 200 and r.json()["borg_cr10"] == 4.5
    r = client.put(f"/api/sessions/{sid}/notes", json={**body, "pain_nrs": 3})
    assert r.json()["pain_nrs"] == 3 and r.json()["note"] == "Tolerated well."
    for field, value in (("pain_nrs", 11), ("pain_nrs", 2.5), ("borg_cr10", -1), ("therapist_initials", "Dr <b>")):
        bad = client.put(f"/api/sessions/{sid}/notes", json={**body, field: value})
        assert bad.status_code == 422, (field, value)
        assert bad.json()["detail"][0]["loc"][-1] == field
    assert client.get(f"/api/sessions/{sid}/notes").json()["pain_nrs"] == 3  # nothing half-written
    assert client.put("/api/sessions/99999/notes", json=body).status_code == 404


def test_progress_over_sessions(client: httpx.Client, patient: dict[str, Any]) -> None:
    progress = client.get(f"/api/subjects/{patient['id']}/progress").json()
    points = progress["points"]
    assert len(points) >= 2
    assert [p["started_at"] for p in points] == sorted(p["started_at"] for p in points)
    point = points[-1]
    # A 0.5 rad sine: the range reached is about 1 rad (57 deg), the end gains are the adapted ones.
    assert 40 < point["rom_deg"] < 70, point
    assert point["rom_rad"] == pytest.approx(point["q_max_rad"] - point["q_min_rad"])
    assert 0 < point["mean_torque_nm"] <= point["peak_torque_nm"]
    assert point["final_kp"] > 300  # APSMC raised Kp from 300
    assert point["pain_nrs"] == 3 and point["borg_cr10"] == 4.5
    assert {s["key"] for s in progress["series"]} >= {"rom_deg", "rmse_deg", "peak_torque_nm", "final_kp"}
    assert progress["extra_series"] == []
    later = client.get(f"/api/subjects/{patient['id']}/progress", params={"since": "2999-01-01"}).json()
    assert later["points"] == []
    assert client.get(f"/api/subjects/{patient['id']}/progress", params={"since": "soon"}).status_code == 422
    assert client.get("/api/subjects/99999/progress").status_code == 404


def pdf_text_and_png(data: bytes) -> tuple[str, np.ndarray]:
    text = "\n".join(page.extract_text() for page in pypdf.PdfReader(io.BytesIO(data)).pages)
    doc = pypdfium2.PdfDocument(data)
    image = doc[0].render(scale=1).to_numpy()
    doc.close()
    return text, image


def test_the_session_report_reads_back(client: httpx.Client, patient: dict[str, Any]) -> None:
    sid = client.get(f"/api/subjects/{patient['id']}").json()["last_session"]["id"]
    r = client.get(f"/api/sessions/{sid}/report.pdf")
    assert r.status_code == 200 and r.headers["content-type"] == "application/pdf"
    assert len(pypdf.PdfReader(io.BytesIO(r.content)).pages) == 1
    text, image = pdf_text_and_png(r.content)
    for expected in (
        "P-R01",
        "Swing 2 s",
        "Completed",
        "Range of motion reached",
        "Tolerated well.",
        "Borg CR10",
        "Session started",
        "Signature",
        "Affected: ",  # the side and diagnosis were left out
        "ACL repair",
    ):
        assert expected in text, (expected, text)
    assert "Kp " not in text and "Gains at the end" not in text  # the engineer's values stay on the page
    assert image.shape[0] > 800 and image.shape[1] > 500
    assert (image[..., :3] < 128).mean() > 0.005  # something is drawn (text, plots)


def test_the_progress_report_reads_back(client: httpx.Client, patient: dict[str, Any]) -> None:
    r = client.get(f"/api/subjects/{patient['id']}/progress.pdf", params={"since": "2000-01-01"})
    assert r.status_code == 200, r.text
    text, image = pdf_text_and_png(r.content)
    for expected in ("progress report", "P-R01", "ACL repair", "Range of motion reached", "Swing 2 s"):
        assert expected in text, (expected, text)
    assert "Gains at the end" not in text and "Kp" not in text  # the engineer's values stay on the page
    assert image.shape[0] > 800


def test_the_progress_report_names_each_ending_whole(client: httpx.Client) -> None:
    # A session stopped by a safety check was listed as "Stopped by a safety…".
    other = client.post("/api/subjects", json={"code": "P-R02", "body_mass_kg": 70, "height_m": 1.75}).json()
    wait_idle(client)
    safety = {**STALL_TOLERANT_SAFETY, "tracking_error_limit_rad": 0.002}  # trips within the first ticks
    r = client.post("/api/sessions", json={"subject_id": other["id"], **SETTINGS, "safety": safety})
    assert r.status_code == 201, r.text
    assert finished(client, r.json()["id"])["status"] == "faulted"
    pdf = client.get(f"/api/subjects/{other['id']}/progress.pdf", params={"since": "2000-01-01"})
    assert pdf.status_code == 200, pdf.text
    text, _ = pdf_text_and_png(pdf.content)
    assert "Safety stop" in text and "Stopped by a safety…" not in text, text


def test_the_csv_carries_the_error_and_its_metadata(client: httpx.Client, patient: dict[str, Any]) -> None:
    sid = client.get(f"/api/subjects/{patient['id']}").json()["last_session"]["id"]
    lines = client.get(f"/api/sessions/{sid}/export.csv").text.splitlines()
    meta = read_metadata(lines)
    assert meta["patient"] == "P-R01" and meta["outcome"] == "completed" and meta["protocol"] == "Swing 2 s"
    assert json.loads(meta["safety limits"])["max_stall_s"] == STALL_TOLERANT_SAFETY["max_stall_s"]
    body = "\n".join(line for line in lines if not line.startswith("#"))
    data = np.genfromtxt(io.StringIO(body), delimiter=",", names=True)
    assert data.dtype.names is not None and data.dtype.names[-1] == "error_rad"
    np.testing.assert_allclose(data["error_rad"], data["q_des_rad"] - data["q_rad"], atol=1e-6)


def test_events_and_configuration_in_words(client: httpx.Client, patient: dict[str, Any]) -> None:
    sid = client.get(f"/api/subjects/{patient['id']}").json()["last_session"]["id"]
    texts = [e["text"] for e in client.get(f"/api/sessions/{sid}/events").json()]
    assert texts[0].startswith("Session started") and texts[-1] == "Session ended: completed."
    lines = client.get(f"/api/sessions/{sid}/configuration").json()
    by_label = {line["label"]: line["value"] for line in lines}
    assert by_label["Exercise"] == "Knee swing" and by_label["Middle of the swing"] == "46° flexion"
    assert by_label["Swing"] == "± 28.6°"
    session = client.get(f"/api/sessions/{sid}").json()
    assert session["ending"]["title"] == "Completed"
