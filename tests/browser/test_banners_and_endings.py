"""Banners, notices and endings: each belongs to the session it speaks of and says what happened."""

from __future__ import annotations

import re
import time
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, expect

from tests.browser.helpers import code, open_run, wait_running, without_3d_view
from tests.support.runtime import STALL_TOLERANT_SAFETY

if TYPE_CHECKING:
    from tests.browser.conftest import App, ConsoleLog

pytestmark = pytest.mark.browser

LONG_HOLD = {"kind": "hold", "duration_s": 30}


def start(app: App, subject_id: int, trajectory: dict | None = None, **extra: object) -> int:
    app.wait_idle()
    body = {"subject_id": subject_id, "trajectory": trajectory or LONG_HOLD, "safety": STALL_TOLERANT_SAFETY, **extra}
    r = app.http.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def test_a_fault_banner_stays_with_its_session(page: Page, app: App) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    other = app.run_session(subject["id"], duration_s=1.0)
    open_run(page, subject)
    sid = start(app, subject["id"])
    wait_running(page)
    assert app.http.post("/api/estop").status_code == 202
    banner = page.get_by_test_id("fault-banner")
    expect(banner).to_be_visible()
    expect(banner).to_contain_text(f"{sid}")
    # The History page and another session's page are not about that session.
    page.goto("/#/history")
    expect(page.get_by_test_id("history-table").locator(f'tr[data-session="{sid}"]')).to_be_visible()
    expect(banner).to_be_hidden()
    page.goto(f"/#/session/{other['id']}")
    expect(page.get_by_test_id("sum-outcome")).to_contain_text("Completed")
    expect(banner).to_be_hidden()
    # Its own page still says how it ended.
    page.goto(f"/#/session/{sid}")
    expect(page.get_by_test_id("session-outcome")).to_contain_text("E-STOP")


def test_a_started_notice_does_not_stack_under_an_old_fault(page: Page, app: App) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    open_run(page, subject)
    sid = start(app, subject["id"])
    wait_running(page)
    page.get_by_test_id("estop").click()
    expect(page.get_by_test_id("fault-banner")).to_be_visible()
    app.wait_idle()
    page.get_by_test_id("start").click()
    notice = page.get_by_test_id("notice")
    expect(notice).to_contain_text("started")
    new_id = wait_running(page)
    assert new_id != sid
    # The e-stop of the session before is no longer shown while the new one runs.
    expect(page.get_by_test_id("fault-banner")).to_be_hidden()
    expect(page.locator("#banners .banner-fault:visible")).to_have_count(0)
    page.get_by_test_id("stop").click()
    app.wait_idle()


def test_stop_after_the_end_says_so_in_words(page: Page, app: App) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    open_run(page, subject)
    sid = start(app, subject["id"], trajectory={"kind": "hold", "duration_s": 1.0})
    expect(page.get_by_test_id("last-session")).to_contain_text(f"#{sid}", timeout=20_000)
    page.get_by_test_id("stop").click()
    notice = page.get_by_test_id("notice")
    expect(notice).to_be_visible()
    expect(notice).not_to_contain_text("409")
    expect(notice).to_contain_text(re.compile("no session is running|already ended", re.I))


def test_a_second_start_is_refused_where_it_is_seen(page: Page, app: App, console: ConsoleLog) -> None:
    console.allow(r"status of 409")
    without_3d_view(page)
    subject = app.create_subject(code())
    open_run(page, subject)
    sid = start(app, subject["id"])
    wait_running(page)
    page.evaluate("() => window.scrollTo(0, 0)")
    before = app.session_total()
    page.get_by_test_id("start").click()
    notice = page.get_by_test_id("notice")
    expect(notice).to_contain_text(re.compile(rf"session {sid}.*running", re.I))
    expect(notice).to_be_in_viewport(ratio=1.0)
    assert app.session_total() == before
    page.get_by_test_id("stop").click()
    app.wait_idle()


def test_endings_are_told_apart(page: Page, app: App) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    open_run(page, subject)
    last = page.get_by_test_id("last-session")
    # Completed.
    done = start(app, subject["id"], trajectory={"kind": "hold", "duration_s": 1.0})
    expect(last).to_contain_text(f"#{done}", timeout=20_000)
    expect(last).to_have_attribute("data-ending", "completed")
    expect(last).to_contain_text("Completed")
    # Operator stop.
    stopped = start(app, subject["id"])
    wait_running(page)
    page.get_by_test_id("stop").click()
    expect(last).to_contain_text(f"#{stopped}", timeout=20_000)
    expect(last).to_have_attribute("data-ending", "stopped")
    expect(last).to_contain_text("Stopped by the operator")
    # Operator E-STOP.
    estopped = start(app, subject["id"])
    wait_running(page)
    page.get_by_test_id("estop").click()
    expect(last).to_contain_text(f"#{estopped}", timeout=20_000)
    expect(last).to_have_attribute("data-ending", "estopped")
    expect(last).to_contain_text("E-STOP")
    # A device fault: the tracking error limit trips.
    faulted = start(
        app,
        subject["id"],
        trajectory={"kind": "min_jerk", "start_rad": -1.5, "end_rad": -0.6, "move_time_s": 2.0, "duration_s": 4.0},
        controller={"kind": "psmc", "force_limit_nm": 0.01},
        safety={**STALL_TOLERANT_SAFETY, "tracking_error_limit_rad": 0.2},
    )
    expect(last).to_contain_text(f"#{faulted}", timeout=20_000)
    expect(last).to_have_attribute("data-ending", "faulted")
    expect(last).to_contain_text("Stopped by a safety check")
    expect(last).to_contain_text("tracking error")
    deadline = time.monotonic() + 5
    while app.session(faulted)["status"] == "running" and time.monotonic() < deadline:
        time.sleep(0.1)
    assert app.session(faulted)["status"] == "faulted"


def test_a_tracking_error_reason_shows_the_value_above_its_limit(page: Page, app: App) -> None:
    # The leg cannot follow (0.01 N m of assistance): the error grows by well under
    # 0.001 rad per tick, so the first value above 0.2 rad rounds to 0.200 at 3 decimals.
    without_3d_view(page)
    subject = app.create_subject(code())
    open_run(page, subject)
    start(
        app,
        subject["id"],
        trajectory={"kind": "min_jerk", "start_rad": -1.5, "end_rad": -0.9, "move_time_s": 6.0, "duration_s": 8.0},
        controller={"kind": "psmc", "force_limit_nm": 0.01},
        safety={**STALL_TOLERANT_SAFETY, "tracking_error_limit_rad": 0.2},
    )
    banner = page.get_by_test_id("fault-banner")
    expect(banner).to_contain_text("tracking error", timeout=20_000)
    text = banner.inner_text()
    found = re.search(r"tracking error (-?[\d.]+) rad above the limit ([\d.]+) rad", text)
    assert found, text
    shown_value, shown_limit = (float(g) for g in found.groups())
    assert abs(shown_value) > shown_limit, text
