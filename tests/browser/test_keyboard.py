"""The therapist's workflow from the keyboard alone: choose the patient, set the exercise, Start, Stop, E-STOP."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, expect

from tests.browser.helpers import code, open_run, tolerate_machine_stalls, wait_running, without_3d_view

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser


def tab_to(page: Page, selector: str, limit: int = 120) -> None:
    """Press Tab until the element of ``selector`` has the focus (it must be reachable in ``limit`` presses)."""
    for _ in range(limit):
        if page.evaluate(f"() => document.activeElement === document.querySelector({selector!r})"):
            return
        page.keyboard.press("Tab")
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
