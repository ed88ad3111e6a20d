"""axe-core on every page, and on the states a page takes in use: no critical or serious violation.

The states: a form open with a field refused, the delete question, a session running
with its live limits open, the bar after E-STOP, the engineer's parts unfolded. The
full-screen E-STOP alarm is checked where it is raised (``test_estop_paths``). axe-core
is vendored in ``tests/browser/vendor/`` (``helpers.AXE``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, expect

from tests.browser.helpers import (
    PLOT_TIMEOUT_MS,
    code,
    every_page,
    open_run,
    serious_violations,
    tolerate_machine_stalls,
    traj_input,
    wait_running,
    without_3d_view,
)

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser


def test_no_page_has_a_critical_or_serious_violation(page: Page, app: App) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    done = app.run_session(subject["id"], duration_s=1.0)
    found = {}
    for route in every_page(subject["id"], done["id"]):
        page.goto(f"/{route}")
        page.wait_for_selector("html[data-ready]")
        page.wait_for_timeout(500)  # the view's data drawn
        violations = serious_violations(page)
        if violations:
            found[route] = violations
    assert found == {}, found


def test_no_state_in_use_has_a_critical_or_serious_violation(page: Page, app: App) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    done = app.run_session(subject["id"], duration_s=1.0)
    found: dict[str, list[str]] = {}

    def check(state: str) -> None:
        violations = serious_violations(page)
        if violations:
            found[state] = violations

    # The Run page: a new patient's form open, an exercise value refused at its field.
    open_run(page, subject)
    page.get_by_role("button", name="New patient…").click()
    check("run: new patient form")
    page.reload()
    page.wait_for_selector("html[data-ready]")
    open_run(page, subject)
    traj_input(page, "duration_s").fill("")
    page.get_by_test_id("start-form").click()
    expect(page.locator('[data-error-for="trajectory.duration_s"]')).to_contain_text("enter a value")
    check("run: a field refused, Advanced open")
    # The delete question.
    page.get_by_test_id("delete-subject").click()
    expect(page.get_by_test_id("delete-subject-confirm")).to_be_visible()
    check("run: the delete question")
    page.get_by_test_id("cancel-delete-subject").click()

    # A session running, its live limits open; then the bar and the card after E-STOP.
    traj_input(page, "duration_s").fill("60")
    tolerate_machine_stalls(page)
    page.get_by_test_id("start-form").click()
    wait_running(page)
    page.get_by_test_id("live-limits").locator("summary").click()
    check("run: a session running, live limits open")
    page.get_by_test_id("estop").click()
    expect(page.get_by_test_id("bar-state")).to_contain_text("E-STOPPED", timeout=10_000)
    app.wait_idle()
    check("run: after E-STOP")

    # The patients list with its form open and a row's delete question.
    page.goto("/#/patients")
    page.wait_for_selector("html[data-ready]")
    page.get_by_test_id("add-patient").click()
    expect(page.get_by_test_id("patient-form")).to_be_visible()
    check("patients: the form open")
    row = page.locator(f'#patients-table tr:has-text("{subject["code"]}")')
    row.get_by_role("button", name="Delete…").click()
    check("patients: a row's delete question")

    # A session's record and a patient's progress with the engineer's parts unfolded.
    page.goto(f"/#/session/{done['id']}")
    page.wait_for_selector("html[data-ready]")
    page.get_by_test_id("session-engineering").locator("summary").click()
    page.get_by_test_id("plot-gains").check()
    expect(page.locator("#session-plot .main-svg").first).to_be_visible(timeout=PLOT_TIMEOUT_MS)
    check("session: engineering and gains shown")
    page.goto(f"/#/progress/{subject['id']}")
    page.wait_for_selector("html[data-ready]")
    page.get_by_test_id("progress-engineering").locator("summary").click()
    expect(page.locator('[data-testid="progress-final_kp"] .main-svg').first).to_be_visible(timeout=PLOT_TIMEOUT_MS)
    check("progress: the gains unfolded")
    assert found == {}, found
