"""The limits of the running session, changed from the live card."""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, Route, expect

from tests.browser.helpers import (
    code,
    open_run,
    tolerate_machine_stalls,
    traj_input,
    wait_running,
    without_3d_view,
)
from tests.support.runtime import MACHINE_STALL_S

if TYPE_CHECKING:
    from tests.browser.conftest import App, ConsoleLog

pytestmark = pytest.mark.browser


def limits_input(page: Page, path: str):
    """An input of the live panel "Limits of the running session" (path like "safety.ramp_s")."""
    return page.get_by_test_id(f"ll-{path}")


def limits_changed(app: App, sid: int) -> list[dict]:
    r = app.http.get(f"/api/sessions/{sid}/events")
    assert r.status_code == 200, r.text
    return [e for e in r.json() if e["kind"] == "limits_changed"]


def test_limits_of_the_running_session_change_from_the_live_panel(
    page: Page, app: App, console: ConsoleLog, screenshots: Path
) -> None:
    # Refused changes answer 422, the change held until after the e-stop 409: chromium
    # logs every 4xx response of a fetch.
    console.allow(r"Failed to load resource: the server responded with a status of (422|409)")
    without_3d_view(page)
    subject = app.create_subject(code())
    app.wait_idle()
    open_run(page, subject)
    panel = page.get_by_test_id("live-limits")
    expect(panel).to_be_hidden()  # nothing runs
    sent: list[dict] = []
    page.on(
        "request",
        lambda r: sent.append(r.post_data_json) if r.method == "PATCH" and r.url.endswith("/limits") else None,
    )

    traj_input(page, "duration_s").fill("60")
    tolerate_machine_stalls(page)
    page.get_by_test_id("start-form").click()
    sid = wait_running(page)
    expect(panel).to_be_visible()
    expect(page.get_by_test_id("ll-session")).to_contain_text(f"#{sid}")
    panel.locator("summary").click()
    # The fields show the limits in force, the stall tolerance typed in the form included.
    tracking = limits_input(page, "safety.tracking_error_limit_rad")
    kp_max = limits_input(page, "gain_limits.kp_max")
    expect(tracking).to_have_value("0.8")
    expect(kp_max).to_have_value("1000")
    expect(limits_input(page, "safety.max_stall_s")).to_have_value(str(MACHINE_STALL_S))
    apply = page.get_by_test_id("apply-limits")
    expect(apply).to_be_disabled()  # nothing edited yet

    # A safety limit and a gain limit: only the edited values are sent.
    tracking.fill("0.7")
    kp_max.fill("900")
    apply.click()
    expect(page.get_by_test_id("notice")).to_contain_text(f"Limits of session {sid} changed")
    expect(page.get_by_test_id("notice")).to_contain_text("Tracking error limit (rad) 0.7")
    expect(page.get_by_test_id("notice")).to_contain_text("Kp max 900")
    expect(apply).to_be_disabled()
    expect(tracking).to_have_value("0.7")
    assert sent == [{"safety": {"tracking_error_limit_rad": 0.7}, "gain_limits": {"kp_max": 900}}]
    deadline = time.monotonic() + 10.0
    while len(events := limits_changed(app, sid)) < 2:
        assert time.monotonic() < deadline, f"no limits_changed events: {events}"
        time.sleep(0.1)
    safety = next(e["data"]["safety"] for e in events if "safety" in e["data"])
    gains = next(e["data"]["gain_limits"] for e in events if "gain_limits" in e["data"])
    assert safety["tracking_error_limit_rad"] == 0.7
    assert safety["max_stall_s"] == MACHINE_STALL_S  # the others stay
    assert gains["kp_max"] == 900
    assert gains["kp_min"] == 50
    assert app.http.get("/api/status").json()["state"] == "running"

    # A range of motion the running sine (-0.8 +/- 0.6 rad) leaves: the server's reason at the field.
    rom_max = limits_input(page, "safety.rom_max_rad")
    rom_max_in_force = rom_max.input_value()
    rom_max.fill("-0.5")
    apply.click()
    rom_error = panel.locator('[data-error-for="safety.rom_max_rad"]')
    expect(rom_error).to_contain_text("the running trajectory leaves the range of motion")
    expect(rom_max).to_have_attribute("aria-invalid", "true")
    expect(page.get_by_test_id("limits-error")).to_contain_text("Not applied")
    page.screenshot(path=str(screenshots / "09-live-limits-refused.png"))
    # "Revert edits" shows the limits in force again.
    page.get_by_test_id("revert-limits").click()
    expect(rom_max).to_have_value(rom_max_in_force)
    expect(rom_error).to_be_empty()
    expect(apply).to_be_disabled()

    # A gain limit min above its max.
    kd_min = limits_input(page, "gain_limits.kd_min")
    kd_min.fill("40")  # Kd max is 30
    apply.click()
    kd_error = panel.locator('[data-error-for="gain_limits.kd_min"]')
    expect(kd_error).to_contain_text("must not exceed kd_max")
    expect(kd_min).to_have_attribute("aria-invalid", "true")
    assert sent[1:] == [{"safety": {"rom_max_rad": -0.5}}, {"gain_limits": {"kd_min": 40}}]
    time.sleep(0.3)
    assert len(limits_changed(app, sid)) == 2  # nothing refused was applied

    # A change request that hangs does not hold up E-STOP (Escape, typed in the panel).
    hung: list[Route] = []
    page.route(re.compile(r"/api/sessions/\d+/limits$"), lambda route: hung.append(route))
    kd_min.fill("2")
    apply.click()
    for _ in range(200):
        if hung:
            break
        page.wait_for_timeout(50)
    assert hung, "the change request should be pending"
    kd_min.focus()
    page.keyboard.press("Escape")
    banner = page.get_by_test_id("fault-banner")
    expect(banner).to_be_visible()
    expect(banner).to_contain_text(re.compile("e-stop", re.I))
    expect(panel).to_be_hidden()
    session = app.session(sid)
    assert session["status"] == "estopped", session
    assert "e-stop" in session["reason"].lower()
    # Let the held request through: the session no longer runs.
    with page.expect_response(re.compile(r"/limits$")) as answer:
        hung[0].continue_()
    assert answer.value.status == 409
    page.unroute(re.compile(r"/api/sessions/\d+/limits$"))
