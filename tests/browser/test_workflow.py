"""The therapist's whole workflow in one go, as at the bedside.

Create a patient, save a protocol, run it, e-stop a second run, write the note, open the
patient's progress, download the session report (PDF) and the export (CSV). Screenshots
of each screen go to test-output/screenshots/.
"""

from __future__ import annotations

import io
import re
import time
from pathlib import Path
from typing import TYPE_CHECKING

import pypdf
import pypdfium2
import pytest
from playwright.sync_api import Page, expect

from tests.browser.helpers import (
    PLOT_TIMEOUT_MS,
    code,
    tolerate_machine_stalls,
    traj_input,
    wait_running,
    without_3d_view,
)

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser


REPORT_TIMEOUT_MS = 30_000
"""How long a PDF report may take. A server's first report starts its worker process
(matplotlib and its PDF backend load: 2.9 s of the first report's 3 s on a quiet machine,
later reports 0.2 s); in a test run on two cores it once took over the page's 10 s."""


def test_the_bedside_workflow(page: Page, app: App, screenshots: Path) -> None:
    without_3d_view(page)
    page.set_viewport_size({"width": 1440, "height": 900})
    patient = code()
    notice = page.get_by_test_id("notice")

    # 1. A new patient, on the Patients page.
    page.goto("/#/patients")
    page.wait_for_selector("html[data-ready]")
    page.get_by_test_id("add-patient").click()
    page.locator("#pf-code").fill(patient)
    page.locator("#pf-side").select_option("right")
    page.locator("#pf-diagnosis").fill("Total knee replacement, week 3")
    page.get_by_test_id("save-patient").click()
    expect(notice).to_contain_text(f"Patient {patient} created")
    page.get_by_test_id("patient-search").fill(patient[:5])
    row = page.get_by_test_id("patients-table").locator("tbody tr", has_text=patient)
    expect(row).to_contain_text("Total knee replacement")
    expect(row).to_contain_text("none yet")
    page.screenshot(path=str(screenshots / "30-patients.png"))
    subject = next(s for s in app.http.get("/api/subjects").json() if s["code"] == patient)
    assert subject["affected_side"] == "right"

    # 2. On the Run page: the patient is chosen; an exercise saved as a protocol.
    row.get_by_role("link", name="Run").click()
    expect(page.get_by_test_id("conn")).to_have_text("live")
    expect(page.locator("#subject-select option:checked")).to_have_text(patient)
    expect(page.get_by_test_id("patient-summary")).to_contain_text("right side")
    page.select_option("#traj-kind", "sine")
    traj_input(page, "amplitude_rad").fill("20")  # ± 20 degrees
    traj_input(page, "period_s").fill("1.5")
    traj_input(page, "duration_s").fill("3")
    page.select_option("#assistance", "0.75")
    tolerate_machine_stalls(page)
    page.get_by_test_id("save-protocol").click()
    page.get_by_test_id("protocol-name").fill("Gentle swing")
    page.get_by_test_id("confirm-save-protocol").click()
    expect(notice).to_contain_text(f'Protocol "Gentle swing" saved for {patient}')
    expect(page.locator("#protocol-select option:checked")).to_contain_text("Gentle swing")
    protocol = app.http.get("/api/protocols", params={"subject_id": subject["id"], "shared": "false"}).json()[0]
    assert protocol["settings"]["controller"]["force_limit_nm"] == pytest.approx(13.5)
    page.screenshot(path=str(screenshots / "31-protocol.png"))

    # 3. Run it: the session records the protocol; it completes.
    page.get_by_test_id("start").click()
    first = wait_running(page)
    expect(page.get_by_test_id("live-exercise")).to_contain_text("Gentle swing")
    expect(page.get_by_test_id("live-reps")).to_contain_text("of 2")
    page.screenshot(path=str(screenshots / "32-live.png"))
    last = page.get_by_test_id("last-session")
    expect(last).to_have_attribute("data-ending", "completed", timeout=20_000)
    assert app.session(first)["config"]["protocol"]["name"] == "Gentle swing"

    # 4. A second run, e-stopped: "Use last session's settings" fills the form with them; Start
    # starts them (before, the one click started the motor, with no review).
    total = app.session_total()
    page.get_by_test_id("repeat-last").click()
    expect(page.get_by_test_id("notice")).to_contain_text("settings loaded: check the exercise, then Start")
    time.sleep(1.0)
    assert app.session_total() == total and app.http.get("/api/status").json()["state"] != "running"
    page.get_by_test_id("start-form").click()
    second = wait_running(page)
    assert second != first
    page.keyboard.press("Escape")
    expect(page.get_by_test_id("fault-banner")).to_contain_text("E-STOP")
    expect(last).to_have_attribute("data-ending", "estopped", timeout=20_000)
    page.screenshot(path=str(screenshots / "33-estopped.png"))
    estopped = app.session(second)
    assert estopped["status"] == "estopped"
    assert estopped["config"]["request"] == app.session(first)["config"]["request"]

    # 5. The note, the ratings and the initials, on the session's page.
    last.get_by_role("link", name="Write the note").click()
    expect(page.get_by_test_id("session-outcome")).to_contain_text("E-STOP")
    page.get_by_test_id("notes-note").fill("Stopped: the patient felt a pull behind the knee.")
    page.get_by_test_id("notes-borg").select_option("3")
    page.get_by_test_id("notes-pain").select_option("4")
    page.get_by_test_id("notes-initials").fill("J.M.")
    page.get_by_test_id("save-notes").click()
    expect(notice).to_contain_text(f"Notes of session #{second} saved")
    expect(page.get_by_test_id("notes-status")).to_contain_text("Saved")
    page.screenshot(path=str(screenshots / "34-notes.png"), full_page=True)
    notes = app.http.get(f"/api/sessions/{second}/notes").json()
    assert (notes["borg_cr10"], notes["pain_nrs"], notes["therapist_initials"]) == (3, 4, "J.M.")

    # 6. The session report (PDF), read back and rendered.
    with page.expect_download(timeout=REPORT_TIMEOUT_MS) as dl:
        page.get_by_test_id("report-link").click()
    pdf = Path(dl.value.path() or "").read_bytes()
    text = "\n".join(p.extract_text() for p in pypdf.PdfReader(io.BytesIO(pdf)).pages)
    for expected in (patient, "Gentle swing", "Ended by E-STOP", "felt a pull", "Borg CR10", "E-STOP pressed"):
        assert expected in text, (expected, text)
    doc = pypdfium2.PdfDocument(pdf)
    doc[0].render(scale=1).to_pil().save(screenshots / "35-session-report.png")
    doc.close()

    # 7. The export (CSV): error_rad and the metadata.
    with page.expect_download() as dl:
        page.get_by_test_id("csv-link").click()
    lines = Path(dl.value.path() or "").read_text().splitlines()
    assert f'# patient: "{patient}"' in lines and '# outcome: "estopped"' in lines
    assert '# note: "Stopped: the patient felt a pull behind the knee."' in lines
    header = next(line for line in lines if not line.startswith("#")).split(",")
    assert header[-1] == "error_rad"

    # 8. The patient's progress: both sessions, plotted; its report.
    page.get_by_test_id("progress-link").click()
    expect(page.get_by_test_id("progress-title")).to_have_text(f"Progress of {patient}")
    table = page.get_by_test_id("progress-table")
    expect(table.locator("tbody tr")).to_have_count(2)
    expect(table).to_contain_text("Gentle swing")
    expect(page.locator('[data-testid="progress-rom_deg"] .main-svg').first).to_be_visible(timeout=PLOT_TIMEOUT_MS)
    expect(page.get_by_test_id("progress-extra")).to_contain_text("pendulum test")
    # Each exercise is a point; one that did not complete (the E-STOP) is a cross, named on hover.
    points = app.http.get(f"/api/subjects/{subject['id']}/progress").json()["points"]
    drawn = page.evaluate("() => document.querySelector('[data-testid=\"progress-rom_deg\"]').data[0]")
    exercises = [p for p in points if p["exercise"]]
    assert drawn["marker"]["symbol"] == ["circle" if p["status"] == "completed" else "x" for p in exercises]
    assert "x" in drawn["marker"]["symbol"] and "Ended by E-STOP" in drawn["text"]
    # The controller's gains are an engineer's: folded away, drawn once opened.
    gains = page.get_by_test_id("progress-final_kp")
    expect(gains).to_be_hidden()
    page.get_by_test_id("progress-engineering").locator("summary").click()
    expect(gains.locator(".main-svg").first).to_be_visible(timeout=PLOT_TIMEOUT_MS)
    page.screenshot(path=str(screenshots / "36-progress.png"), full_page=True)
    with page.expect_download(timeout=REPORT_TIMEOUT_MS) as dl:
        page.get_by_test_id("progress-pdf").click()
    text = "\n".join(p.extract_text() for p in pypdf.PdfReader(dl.value.path() or "").pages)
    assert "progress report" in text and patient in text and "Total knee replacement" in text
    assert re.search(r"Gentle swing", text)
    assert "Gains at the end" not in text and "Kp" not in text  # the engineer's values stay on the page
