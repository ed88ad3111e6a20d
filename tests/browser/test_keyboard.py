"""The therapist's workflow from the keyboard alone: choose the patient, set the exercise, Start, Stop, E-STOP."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, expect

from tests.browser.helpers import code, open_run, tolerate_machine_stalls, wait_running, without_3d_view

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser


def tab_to(page: Page, selector: str, limit: int = 120, *, backwards: bool = False) -> None:
    """Press Tab (Shift+Tab if ``backwards``) until the element of ``selector`` has the focus (it must
    be reachable in ``limit`` presses)."""
    for _ in range(limit):
        if page.evaluate(f"() => document.activeElement === document.querySelector({selector!r})"):
            return
        page.keyboard.press("Shift+Tab" if backwards else "Tab")
    raise AssertionError(f"{selector} is not reachable with Tab")


def test_a_session_is_set_started_stopped_and_estopped_from_the_keyboard(page: Page, app: App) -> None:
    without_3d_view(page)
    first = app.create_subject(code())
    app.create_subject(code())  # a second patient to move to
    open_run(page, first)
    tolerate_machine_stalls(page)  # a precondition of the machine, not of the keyboard
    page.locator("body").focus()
    tab_to(page, "#subject-select")
    before = page.locator("#subject-select").input_value()
    page.keyboard.press("ArrowDown")  # the next patient in the list (or the one before, from the last)
    if page.locator("#subject-select").input_value() == before:
        page.keyboard.press("ArrowUp")
    chosen = page.locator("#subject-select").input_value()
    assert chosen != before and chosen, (before, chosen)
    tab_to(page, '#traj-fields input[data-path="trajectory.duration_s"]')
    page.keyboard.press("Control+A")
    page.keyboard.type("20")
    tab_to(page, "#btn-start")
    page.keyboard.press("Enter")
    sid = wait_running(page)
    assert app.session(sid)["subject_id"] == int(chosen)
    assert app.session(sid)["config"]["trajectory"]["duration_s"] == 20
    tab_to(page, "#btn-stop")
    page.keyboard.press("Enter")
    expect(page.get_by_test_id("st-state")).to_have_text("bringing the leg to rest", timeout=5_000)
    app.wait_idle()
    tab_to(page, "#btn-start")
    page.keyboard.press("Enter")
    sid2 = wait_running(page)
    assert sid2 != sid
    page.keyboard.press("Escape")  # E-STOP from wherever the focus is
    expect(page.get_by_test_id("bar-state")).to_contain_text("E-STOPPED", timeout=5_000)
    assert app.wait_idle()["state"] == "estopped"


def focused(page: Page) -> str:
    """The focused element's text or value, for a failure message."""
    return page.evaluate("() => document.activeElement?.outerHTML.slice(0, 120) || 'nothing'")


def test_the_records_are_kept_from_the_keyboard(page: Page, app: App) -> None:
    """A new patient, the history filtered to a session, its notes saved and its gains shown, its
    patient's progress: with Tab, the arrows, Enter and Space only."""
    without_3d_view(page)
    for _ in range(30):  # a clinic's list is long: more rows than the Tab presses allowed
        app.create_subject(code())
    subject = app.create_subject(code())
    done = app.run_session(subject["id"], duration_s=1.0)
    open_run(page)
    page.locator("body").focus()

    # Patients: a new one, typed into the form and saved with Enter.
    tab_to(page, 'nav a[data-nav="patients"]')
    page.keyboard.press("Enter")
    expect(page).to_have_url(re.compile(r"#/patients$"))
    page.wait_for_selector("#patients-table tbody tr")
    # Its last session in words (it read "(completed)").
    row = page.locator(f'#patients-table tr:has-text("{subject["code"]}")')
    expect(row).to_contain_text("Completed")
    assert "(completed)" not in row.inner_text()
    tab_to(page, "#btn-add-patient")
    page.keyboard.press("Enter")
    expect(page.locator("#pf-code")).to_be_focused()  # the form opens where typing starts
    new_code = code()
    page.keyboard.type(new_code)
    tab_to(page, "#pf-mass")
    page.keyboard.press("Control+A")
    page.keyboard.type("72,5")  # a decimal comma, as typed
    page.keyboard.press("Enter")
    expect(page.get_by_test_id("notice")).to_contain_text(f"Patient {new_code} created")
    # The focus is back where the form was opened, not on a hidden field: the pages are a few
    # presses of Shift+Tab away, and not beyond every row of the list.
    expect(page.locator("#btn-add-patient")).to_be_focused()
    created = [s for s in app.http.get("/api/subjects").json() if s["code"] == new_code]
    assert [s["body_mass_kg"] for s in created] == [72.5]

    # History: filtered by its ending, the session opened from its link.
    tab_to(page, 'nav a[data-nav="history"]', limit=10, backwards=True)
    page.keyboard.press("Enter")
    expect(page).to_have_url(re.compile(r"#/history$"))
    tab_to(page, "#f-status")
    for _ in range(12):  # the arrows move through the endings to "Completed"
        if page.locator("#f-status").input_value() == "completed":
            break
        page.keyboard.press("ArrowDown")
    assert page.locator("#f-status").input_value() == "completed", focused(page)
    link = f'#history-table tr[data-session="{done["id"]}"] a'
    page.wait_for_selector(link)
    tab_to(page, link)
    page.keyboard.press("Enter")
    expect(page).to_have_url(re.compile(rf"#/session/{done['id']}$"))
    page.wait_for_selector("html[data-ready]")

    # The session's notes, saved with Enter on the button; the gains shown with Space.
    tab_to(page, "#notes-note")
    page.keyboard.type("Walked in without crutches.")
    tab_to(page, '[data-testid="save-notes"]')
    page.keyboard.press("Enter")
    expect(page.get_by_test_id("notice")).to_contain_text(f"Notes of session #{done['id']} saved")
    assert app.http.get(f"/api/sessions/{done['id']}/notes").json()["note"] == "Walked in without crutches."
    tab_to(page, "#plot-gains")
    page.keyboard.press("Space")
    page.wait_for_function("() => document.getElementById('session-plot').data?.length === 7")

    # The patient's progress, from the session's link to it.
    tab_to(page, "#progress-link")
    page.keyboard.press("Enter")
    expect(page.get_by_test_id("progress-title")).to_have_text(f"Progress of {subject['code']}")
    expect(page.get_by_test_id("progress-table").locator(f'tr[data-session="{done["id"]}"]')).to_be_visible()
