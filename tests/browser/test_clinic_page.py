"""The clinic indicator of the page, on a device uploading to a real PostgreSQL and on the clinic station."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, expect

from tests.browser.conftest import App, ConsoleLog, open_page, run_app
from tests.support.clinic import wait_for

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def clinic_db(pg_cluster) -> str:  # type: ignore[no-untyped-def]
    return str(pg_cluster.url(pg_cluster.new_database()))


@pytest.fixture(scope="module")
def device_app(tmp_path_factory: pytest.TempPathFactory, clinic_db: str) -> Iterator[App]:
    with run_app(tmp_path_factory.mktemp("clinic-device"), "--clinic", clinic_db, "--no-viewer") as running:
        yield running


def test_device_shows_what_is_left_to_send(browser: Browser, device_app: App, console: ConsoleLog) -> None:
    subject = device_app.create_subject("CL-1")
    device_app.run_session(subject["id"], duration_s=1.0)
    wait_for(lambda: device_app.http.get("/api/clinic").json()["pending_total"] == 0, what="the session's upload")
    with open_page(browser, device_app.base_url, console) as page:
        page.goto("/#/history")
        expect(page.get_by_test_id("bar-clinic")).to_have_text("clinic: up to date", timeout=15_000)
    assert console.unexpected() == []


def test_station_shows_devices_and_filters_by_device(
    browser: Browser, device_app: App, clinic_db: str, console: ConsoleLog, tmp_path: Path, screenshots: Path
) -> None:
    device_id = device_app.http.get("/api/clinic").json()["device_id"]
    with (
        run_app(tmp_path, "--store", clinic_db, "--no-viewer") as station,
        open_page(browser, station.base_url, console) as page,
    ):
        page.goto("/#/history")
        expect(page.get_by_test_id("bar-clinic")).to_have_text("clinic station · 1 device", timeout=15_000)
        select = page.get_by_test_id("filter-device")
        expect(select.locator("option")).to_have_count(2)
        select.select_option(device_id)
        expect(page.get_by_test_id("history-count")).to_have_text("1 of 1 session", timeout=10_000)
        page.screenshot(path=str(screenshots / "clinic-station-history.png"))
    assert console.unexpected() == []


def test_notes_written_on_the_device_are_edited_on_the_station_and_come_back(
    browser: Browser, device_app: App, clinic_db: str, console: ConsoleLog, tmp_path: Path, screenshots: Path
) -> None:
    subject = device_app.create_subject("CL-2")
    session = device_app.run_session(subject["id"], duration_s=1.0)
    written = {"note": "knee stiff at the start", "borg_cr10": 3, "pain_nrs": 2, "therapist_initials": "DV"}
    r = device_app.http.put(f"/api/sessions/{session['id']}/notes", json=written)
    assert r.status_code == 200, r.text
    wait_for(lambda: device_app.http.get("/api/clinic").json()["pending_total"] == 0, what="the notes' upload")
    with (
        run_app(tmp_path, "--store", clinic_db, "--no-viewer") as station,
        open_page(browser, station.base_url, console) as page,
    ):
        (on_station,) = [
            s
            for s in station.http.get("/api/sessions", params={"limit": 1000}).json()["items"]
            if s["uuid"] == session["uuid"]
        ]
        page.goto(f"/#/session/{on_station['id']}")
        note = page.get_by_test_id("notes-note")
        expect(note).to_have_value("knee stiff at the start", timeout=15_000)
        expect(page.get_by_test_id("notes-initials")).to_have_value("DV")
        note.fill("knee stiff at the start; better after 5 min")
        page.get_by_test_id("notes-pain").select_option("1")
        page.get_by_test_id("save-notes").click()
        expect(page.get_by_test_id("notes-status")).to_contain_text("Saved")
        page.screenshot(path=str(screenshots / "clinic-station-notes.png"), full_page=True)

    def back_on_device() -> bool:
        notes = device_app.http.get(f"/api/sessions/{session['id']}/notes").json()
        return bool(notes["note"].endswith("better after 5 min") and notes["pain_nrs"] == 1)

    wait_for(back_on_device, what="the station's edit reaching the device")
    notes = device_app.http.get(f"/api/sessions/{session['id']}/notes").json()
    assert notes["borg_cr10"] == 3 and notes["therapist_initials"] == "DV"  # fields not edited are kept
    assert console.unexpected() == []
