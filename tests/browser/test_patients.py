"""Patients: created, chosen, deleted only without recorded sessions; the Patients page."""

from __future__ import annotations

import contextlib
import re
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import Page, Route, expect

from tests.browser.helpers import (
    code,
    open_run,
    without_3d_view,
)

if TYPE_CHECKING:
    from tests.browser.conftest import App, ConsoleLog

pytestmark = pytest.mark.browser


def test_delete_subject_asks_first_and_keeps_subjects_with_sessions(
    page: Page, app: App, console: ConsoleLog, screenshots: Path
) -> None:
    # The refused delete answers 409: chromium logs every 4xx response of a fetch.
    console.allow(r"Failed to load resource: the server responded with a status of 409")
    recorded = app.create_subject(code())
    assert app.run_session(recorded["id"])["status"] == "completed"
    without_3d_view(page)
    deletes: list[str] = []
    page.on("request", lambda r: deletes.append(r.url) if r.method == "DELETE" else None)
    dialogs: list[str] = []
    page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
    open_run(page)
    chooser = page.get_by_test_id("subject-select")
    notice = page.get_by_test_id("notice")
    confirm = page.get_by_test_id("delete-subject-confirm")

    # A subject created in the page.
    page.get_by_role("button", name="New patient…").click()
    new_code = code()
    page.get_by_label("Code (pseudonym)").fill(new_code)
    page.get_by_test_id("create-subject").click()
    expect(notice).to_contain_text(f"Patient {new_code} created")
    expect(page.locator("#subject-select option:checked")).to_contain_text(new_code)
    new_id = page.locator("#subject-select").input_value()

    # The page asks first; the safe answer has the focus, and Cancel deletes nothing.
    page.get_by_test_id("delete-subject").click()
    expect(confirm).to_be_visible()
    expect(confirm).to_contain_text(f"Delete patient {new_code}?")
    expect(page.get_by_test_id("cancel-delete-subject")).to_be_focused()
    page.get_by_test_id("cancel-delete-subject").click()
    expect(confirm).to_be_hidden()
    expect(chooser.locator("option", has_text=new_code)).to_have_count(1)
    assert deletes == []
    # While the question is shown, E-STOP (Escape) still works (nothing runs: harmless).
    page.get_by_test_id("delete-subject").click()
    with page.expect_request(lambda r: r.url.endswith("/api/estop") and r.method == "POST"):
        page.keyboard.press("Escape")
    expect(notice).to_contain_text("E-STOP sent (Esc key) — accepted by the server")
    expect(confirm).to_be_visible()
    # A preview of the patient's exercise is still on its way when the delete goes out:
    # it is dropped, not answered "no such patient" after the delete.
    held: list[Route] = []
    page.route(re.compile(r"/api/trajectories/preview"), lambda route: held.append(route))
    failed: list[str] = []
    page.on("requestfailed", lambda r: failed.append(r.url) if "/api/trajectories/preview" in r.url else None)
    answered: list[int] = []
    page.on("response", lambda r: answered.append(r.status) if "/api/trajectories/preview" in r.url else None)
    page.get_by_test_id("preview").click()
    for _ in range(100):
        if held:
            break
        page.wait_for_timeout(50)
    assert held, "the preview request should be on its way"
    page.get_by_test_id("confirm-delete-subject").click()
    expect(notice).to_contain_text(f"Patient {new_code} deleted")
    expect(chooser.locator("option", has_text=new_code)).to_have_count(0)
    page.unroute(re.compile(r"/api/trajectories/preview"))
    for route in held:
        with contextlib.suppress(PlaywrightError):
            route.continue_()
    expect(page.get_by_test_id("preview-status")).not_to_contain_text("Preview failed")
    assert any(f"subject_id={new_id}&" in u for u in failed), failed
    assert 404 not in answered, answered
    assert new_code not in [s["code"] for s in app.http.get("/api/subjects").json()]

    # A subject with a recorded session is refused, with the server's reason, and stays.
    chooser.select_option(str(recorded["id"]))
    page.get_by_test_id("delete-subject").click()
    expect(confirm).to_contain_text(f"Delete patient {recorded['code']}?")
    page.get_by_test_id("confirm-delete-subject").click()
    refusal = page.get_by_test_id("subject-delete-error")
    expect(refusal).to_contain_text(f"{recorded['code']} was not deleted")
    expect(refusal).to_contain_text("a patient with recorded sessions cannot be deleted")
    expect(refusal).to_contain_text("(1 recorded session)")  # counted by the server
    expect(refusal).not_to_contain_text("cascade")  # the API's option is not the therapist's
    expect(chooser.locator("option", has_text=recorded["code"])).to_have_count(1)
    expect(page.locator("#subject-select option:checked")).to_contain_text(recorded["code"])
    page.screenshot(path=str(screenshots / "10-delete-subject-refused.png"))
    assert app.http.get(f"/api/subjects/{recorded['id']}").status_code == 200
    assert app.http.get("/api/sessions", params={"subject_id": recorded["id"]}).json()["total"] == 1
    # Never the cascade (it would delete the recorded sessions), never a browser dialog.
    assert len(deletes) == 2, deletes
    assert not any("cascade" in url for url in deletes), deletes
    assert dialogs == []


def test_the_patients_page_asks_in_full_and_refuses_in_clinical_words(
    page: Page, app: App, console: ConsoleLog
) -> None:
    # It asked only "Delete KO-0999?", and its refusal said "pass cascade=True".
    console.allow(r"Failed to load resource: the server responded with a status of 409")  # the refusal itself
    without_3d_view(page)
    recorded = app.create_subject(code())
    app.run_session(recorded["id"], duration_s=1.0)
    page.goto("/#/patients")
    page.wait_for_selector("html[data-ready]")
    page.get_by_test_id("patient-search").fill(recorded["code"])
    expect(page.get_by_test_id("patients-table").locator("tbody tr")).to_have_count(1)  # the search has applied
    row = page.get_by_test_id("patients-table").locator("tbody tr", has_text=recorded["code"])
    row.get_by_role("button", name="Delete…").click()
    expect(row).to_contain_text(f"Delete patient {recorded['code']}? This cannot be undone.")
    expect(row).to_contain_text("A patient with recorded sessions is not deleted")
    row.get_by_role("button", name="Delete", exact=True).click()
    notice = page.get_by_test_id("notice")
    expect(notice).to_contain_text(f"{recorded['code']} was not deleted (1 recorded session)")
    expect(notice).not_to_contain_text("cascade")
    assert app.http.get(f"/api/subjects/{recorded['id']}").status_code == 200
