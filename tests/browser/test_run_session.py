"""Running a session from the page: the form, the preview, the live card, Stop and E-STOP."""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, Route, expect

from tests.browser.helpers import (
    ESTOP_REASONS,
    PLOT_TIMEOUT_MS,
    code,
    listener_answers,
    open_advanced,
    open_run,
    tolerate_machine_stalls,
    traj_input,
    viser_frame,
    wait_running,
    with_3d_view,
    without_3d_view,
)
from tests.support.runtime import STALL_TOLERANT_SAFETY

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser


def test_create_subject_preview_start_and_estop_by_click(page: Page, app: App, screenshots: Path) -> None:
    # Tall enough to see the whole form in one viewport screenshot (a full-page
    # screenshot re-renders viser's WebGL canvas in software: seconds).
    page.set_viewport_size({"width": 1400, "height": 1750})
    open_run(page)
    # Create a subject in the page.
    page.get_by_role("button", name="New patient…").click()
    subject_code = code()
    page.get_by_label("Code (pseudonym)").fill(subject_code)
    page.get_by_label("Body mass (kg)").fill("64")
    page.get_by_label("Height (m)", exact=True).fill("1.76")
    page.get_by_test_id("create-subject").click()
    expect(page.get_by_test_id("notice")).to_contain_text(f"Patient {subject_code} created")
    expect(page.locator("#subject-select option:checked")).to_contain_text(subject_code)
    # Derived plant parameters are shown (under Advanced) and editable.
    open_advanced(page)
    page.locator("#plant-details summary").click()
    j = page.get_by_test_id("plant-J")
    expect(j).to_be_editable()
    assert float(j.input_value()) > 0
    # An edited value is saved as an override of the subject.
    page.get_by_test_id("plant-K").fill("3.5")
    page.get_by_test_id("save-plant").click()
    expect(page.get_by_test_id("notice")).to_contain_text("saved")
    saved = next(s for s in app.http.get("/api/subjects").json() if s["code"] == subject_code)
    assert saved["plant_overrides"] == {"stiffness_nm_rad": 3.5}
    assert saved["plant"]["K"] == 3.5
    expect(page.get_by_test_id("plant-K")).to_have_value("3.5")

    # APSMC with the default preset, a 20 s sine; the preview shows the plan against the ROM.
    # Presets fill the gains, adaptation rates and gain limits.
    page.select_option("#ctl-kind", "apsmc")
    page.select_option("#ctl-preset", "paper")
    expect(page.locator('[data-path="controller.adaptation.kp"]')).to_have_value("30")
    expect(page.locator('[data-path="controller.gain_limits.kp_max"]')).to_have_value("5000")
    page.select_option("#ctl-preset", "default")
    expect(page.locator('[data-path="controller.adaptation.kp"]')).to_have_value("20000")
    expect(page.locator('[data-path="controller.kp"]')).to_have_value("300")
    traj_input(page, "duration_s").fill("20")
    tolerate_machine_stalls(page)
    expect(page.get_by_test_id("preview-status")).to_contain_text("stays within the range of motion")
    expect(page.locator("#preview-plot .main-svg").first).to_be_visible(timeout=PLOT_TIMEOUT_MS)
    page.screenshot(path=str(screenshots / "01-run-preview.png"))

    before = app.session_total()
    page.get_by_test_id("start").click()
    sid = wait_running(page)
    assert app.session_total() == before + 1
    # Live numbers change.
    live = [page.get_by_test_id(k) for k in ("st-elapsed", "st-error", "st-torque", "st-angle")]
    seen = set()
    for _ in range(40):  # the elapsed time shows whole seconds (m:ss): watch for up to ~5 s
        seen.add(tuple(loc.inner_text() for loc in live))
        if len({s[0] for s in seen}) > 1 and len({s[1:] for s in seen}) > 1:
            break
        page.wait_for_timeout(120)
    assert len({s[0] for s in seen}) > 1, seen  # elapsed time moves
    assert len({s[1:] for s in seen}) > 1, seen  # error / torque / angle move
    assert all(s[1] != "—" and s[2] != "—" for s in seen), seen
    expect(page.get_by_test_id("st-gains")).to_contain_text(re.compile(r"KP \d+\.\d+"))
    expect(page.get_by_test_id("live-patient")).to_have_text(subject_code)
    expect(page.get_by_test_id("st-timing")).to_contain_text("missed ticks")
    page.screenshot(path=str(screenshots / "02-live.png"))

    # E-STOP by click: the session ends e-stopped with the reason.
    from_listener = listener_answers(page)
    page.get_by_test_id("estop").click()
    expect(page.get_by_test_id("notice")).to_contain_text("E-STOP sent (button) — accepted by the server")
    banner = page.get_by_test_id("fault-banner")
    expect(banner).to_be_visible()
    expect(banner).to_contain_text(re.compile("e-stop", re.I))
    expect(page.get_by_test_id("last-session")).to_contain_text(f"#{sid}")
    expect(page.get_by_test_id("last-session")).to_have_attribute("data-ending", "estopped")
    session = app.session(sid)
    assert session["status"] == "estopped"
    assert session["reason"] in ESTOP_REASONS
    assert 202 in from_listener  # the e-stop listener was asked, and answered
    page.screenshot(path=str(screenshots / "03-estop-click.png"))


@pytest.mark.alone
def test_estop_key_from_the_3d_view_while_requests_pending(page: Page, app: App, screenshots: Path) -> None:
    with_3d_view(page)
    subject = app.create_subject(code())
    app.wait_idle()
    open_run(page, subject)
    viser_frame(page)
    traj_input(page, "duration_s").fill("60")  # outlasts a slow click into the 3D view (below)
    tolerate_machine_stalls(page)
    page.get_by_test_id("start-form").click()
    sid = wait_running(page)

    # Other requests of the page hang; E-STOP must not queue behind them.
    hung: list[Route] = []
    page.route(re.compile(r"/api/trajectories/preview"), lambda route: hung.append(route))
    for _ in range(5):
        page.get_by_test_id("preview").click()
    for _ in range(100):
        if len(hung) >= 3:
            break
        page.wait_for_timeout(50)
    assert len(hung) >= 3, "the preview requests should be pending"
    # The key works while the embedded 3D view (the viser client) has the focus.
    # As in test_viewer_embed: beside two CPU hogs the software-drawn view took over 10 s to
    # take the click that puts the focus in it (a fresh-clone run failed here); it may take 30 s.
    page.locator("#viser-frame").click(position={"x": 80, "y": 200}, timeout=30_000)
    assert page.evaluate("() => document.activeElement.id") == "viser-frame"
    from_listener = listener_answers(page)
    page.keyboard.press("Escape")
    banner = page.get_by_test_id("fault-banner")
    expect(banner).to_be_visible()
    expect(banner).to_contain_text(re.compile("e-stop", re.I))
    page.screenshot(path=str(screenshots / "04-estop-key.png"))
    session = app.session(sid)
    assert session["status"] == "estopped", session
    assert session["reason"] in ESTOP_REASONS
    expect(page.get_by_test_id("notice")).to_contain_text("accepted by the server")
    assert 202 in from_listener  # the e-stop listener was asked, and answered
    # Let the held requests through (unroute continues them).
    page.unroute(re.compile(r"/api/trajectories/preview"))


def test_stop_button_ends_a_session_started_elsewhere(page: Page, app: App) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    app.wait_idle()
    open_run(page, subject)
    trajectory = {"kind": "hold", "duration_s": 20}
    body = {"subject_id": subject["id"], "trajectory": trajectory, "safety": STALL_TOLERANT_SAFETY}
    r = app.http.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert wait_running(page) == sid
    page.get_by_test_id("stop").click()
    expect(page.get_by_test_id("last-session")).to_contain_text(f"#{sid}")
    expect(page.get_by_test_id("last-session")).to_have_attribute("data-ending", "stopped")
    assert app.session(sid)["status"] == "stopped"
    expect(page.get_by_test_id("fault-banner")).to_be_hidden()
