"""Assistance that cannot do the exercise is said before Start and while the session runs.

Reproduces: at "Moderate (50 %)" the 1 s knee swing of +-35 deg ran at 20 deg RMSE in
every session (the torque capped at 9 N m) and nothing told the therapist.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, expect

from tests.browser.helpers import code, open_run, tolerate_machine_stalls, wait_running, without_3d_view

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser


def test_moderate_assistance_is_said_too_weak_before_start_and_at_its_limit_while_running(page: Page, app: App) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    open_run(page, subject)
    page.select_option("#traj-kind", "sine")
    status = page.locator("#preview-status")
    expect(status).to_contain_text("stays within the range of motion", timeout=15_000)
    expect(status).not_to_have_attribute("data-assistance", "short")
    page.select_option("#assistance", "0.5")
    expect(status).to_have_attribute("data-assistance", "short", timeout=10_000)
    expect(status).to_contain_text("The chosen assistance (9.0 N·m) cannot move")
    expect(status).to_contain_text(f"{subject['code']}'s leg")
    expect(page.get_by_test_id("live-assist")).to_be_hidden()
    tolerate_machine_stalls(page)
    page.get_by_test_id("start").click()  # allowed: the therapist may still want it
    wait_running(page)
    expect(page.get_by_test_id("live-assist")).to_be_visible(timeout=15_000)
    page.get_by_test_id("stop").click()
    expect(page.get_by_test_id("live-assist")).to_be_hidden(timeout=10_000)
    app.wait_idle()
    page.select_option("#assistance", "1")
    expect(status).not_to_have_attribute("data-assistance", "short", timeout=10_000)
