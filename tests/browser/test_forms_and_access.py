"""A refused value shown at its field, a lost connection, the token prompt."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, expect

from tests.browser.helpers import (
    code,
    open_run,
    traj_input,
    without_3d_view,
)

if TYPE_CHECKING:
    from tests.browser.conftest import App, ConsoleLog

pytestmark = pytest.mark.browser


def test_bad_value_shows_the_field_error_and_starts_nothing(
    page: Page, app: App, console: ConsoleLog, screenshots: Path
) -> None:
    # The refused start answers 422: chromium logs every 4xx response of a fetch.
    console.allow(r"Failed to load resource: the server responded with a status of 422")
    without_3d_view(page)
    subject = app.create_subject(code())
    app.wait_idle()
    open_run(page, subject)
    before = app.session_total()

    traj_input(page, "period_s").fill("4")  # slow enough for the velocity limit
    amplitude = traj_input(page, "amplitude_rad")
    amplitude.fill("69")  # 46 deg of flexion +/- 69 deg leaves the range of motion [-3, 100] deg
    expect(page.get_by_test_id("preview-status")).to_contain_text("Not allowed")
    page.get_by_test_id("start-form").click()
    error = page.locator('[data-error-for="trajectory.amplitude_rad"]')
    expect(error).to_contain_text("range of motion")
    expect(amplitude).to_have_attribute("aria-invalid", "true")
    expect(page.get_by_test_id("form-error")).to_contain_text("Not started")
    page.evaluate("() => window.scrollTo(0, 0)")
    page.screenshot(path=str(screenshots / "07-bad-value.png"), full_page=True)
    time.sleep(0.2)
    assert app.session_total() == before

    # The E-STOP key also works while typing in a field (nothing runs: harmless).
    amplitude.focus()
    with page.expect_request(lambda r: r.url.endswith("/api/estop") and r.method == "POST"):
        page.keyboard.press("Escape")
    expect(page.get_by_test_id("notice")).to_contain_text("E-STOP sent (Esc key)")

    # A value pydantic refuses (negative period) is shown at its field too.
    amplitude.fill("29")
    traj_input(page, "period_s").fill("-1")
    page.get_by_test_id("start-form").click()
    expect(page.locator('[data-error-for="trajectory.period_s"]')).not_to_be_empty()
    expect(traj_input(page, "period_s")).to_have_attribute("aria-invalid", "true")
    expect(error).to_be_empty()
    assert app.session_total() == before

    # A subject the server refuses: the reason shows at the field.
    page.get_by_role("button", name="New patient…").click()
    page.get_by_label("Code (pseudonym)").fill("Jane Doe")  # a name, not a pseudonymous code
    page.get_by_test_id("create-subject").click()
    expect(page.locator('[data-serror-for="code"]')).not_to_be_empty()
    expect(page.get_by_label("Code (pseudonym)")).to_have_attribute("aria-invalid", "true")


def test_connection_loss_is_shown_and_the_page_reconnects(page: Page, app: App, console: ConsoleLog) -> None:
    # Offline, chromium logs each failed reconnection attempt as a console error.
    console.allow(r"ERR_INTERNET_DISCONNECTED")
    without_3d_view(page)
    open_run(page)
    banner = page.get_by_test_id("conn-banner")
    expect(banner).to_be_hidden()
    page.context.set_offline(True)
    expect(banner).to_be_visible(timeout=2_000)
    expect(page.get_by_test_id("conn")).to_contain_text("reconnecting")
    page.context.set_offline(False)
    expect(page.get_by_test_id("conn")).to_have_text("live", timeout=10_000)
    expect(banner).to_be_hidden()


def test_token_prompt_login_and_retry(token_page: Page, token_app: App, console: ConsoleLog, screenshots: Path) -> None:
    # Without the token every API call answers 401 (chromium logs each one).
    console.allow(r"status of 401")
    page = token_page
    assert token_app.token
    assert token_app.http.get("/api/subjects").status_code == 401
    page.goto("/#/run")
    dialog = page.locator("#token-dialog")
    expect(dialog).to_be_visible()
    # E-STOP stays usable while the prompt is open.
    expect(page.get_by_test_id("estop")).to_be_enabled()
    page.locator("#token-input").fill("not-the-token")
    page.get_by_test_id("token-submit").click()
    expect(page.locator("#token-error")).to_have_text("Wrong token.")
    page.screenshot(path=str(screenshots / "08-token-prompt.png"))
    page.locator("#token-input").fill(token_app.token)
    page.get_by_test_id("token-submit").click()
    expect(dialog).to_be_hidden()
    page.wait_for_selector("html[data-ready]")
    # The retried requests went through; the telemetry socket uses the login cookie.
    expect(page.get_by_test_id("conn")).to_have_text("live")
    expect(page.get_by_test_id("viser-note")).to_contain_text("switched off")
    assert page.evaluate("() => sessionStorage.getItem('orthosis_token')") == token_app.token
    page.get_by_role("button", name="New patient…").click()
    subject_code = code()
    page.get_by_label("Code (pseudonym)").fill(subject_code)
    page.get_by_test_id("create-subject").click()
    expect(page.get_by_test_id("notice")).to_contain_text(f"Patient {subject_code} created")
    auth = {"Authorization": f"Bearer {token_app.token}"}
    codes = [s["code"] for s in token_app.http.get("/api/subjects", headers=auth).json()]
    assert subject_code in codes
