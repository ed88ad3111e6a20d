"""The therapist's page in Debian's chromium against the real app (issue 6).

Each test opens a fresh browser context. Sessions run on the simulated backend.
Screenshots of the main screens go to test-output/screenshots/.
"""

from __future__ import annotations

import re
import time
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, Route, expect

from tests.support.runtime import MACHINE_STALL_STREAK, STALL_TOLERANT_SAFETY

if TYPE_CHECKING:
    from conftest import App, ConsoleLog

pytestmark = pytest.mark.browser


def code() -> str:
    return f"T{uuid.uuid4().hex[:6]}"


def without_3d_view(page: Page) -> None:
    """Open the page with its "show 3D view" switch off (kept in localStorage).

    For tests that do not look at the live view: on a 2-CPU runner viser's
    software-rendered WebGL costs seconds per screenshot and competes with the control
    loop. The tests of a live session keep the real viser client.
    """
    page.add_init_script("localStorage.setItem('orthosis_3d_view', 'off')")


def open_run(page: Page, subject: dict | None = None) -> None:
    page.goto("/#/run")
    page.wait_for_selector("html[data-ready]")
    expect(page.get_by_test_id("conn")).to_have_text("live")
    if page.get_by_test_id("viser-toggle").is_checked():
        # Loading viser (software WebGL) stalls the page for a while: let it finish.
        page.wait_for_selector("#viser-frame[data-loaded]", state="attached", timeout=30_000)
    if subject is not None:
        page.select_option("#subject-select", str(subject["id"]))


def traj_input(page: Page, name: str):
    return page.locator(f'#traj-fields input[data-path="trajectory.{name}"]')


def tolerate_machine_stalls(page: Page) -> None:
    """Enter the missed-deadline tolerance in the page's own safety-limit field."""
    details = page.locator("#safety-details")
    if details.get_attribute("open") is None:
        details.locator("summary").click()
    page.locator('[data-path="safety.max_missed_streak"]').fill(str(MACHINE_STALL_STREAK))


def wait_running(page: Page) -> int:
    expect(page.get_by_test_id("st-state")).to_have_text("running", timeout=10_000)
    return int(page.get_by_test_id("st-session").inner_text())


def limits_input(page: Page, path: str):
    """An input of the live panel "Limits of the running session" (path like "safety.ramp_s")."""
    return page.get_by_test_id(f"ll-{path}")


def limits_changed(app: App, sid: int) -> list[dict]:
    r = app.http.get(f"/api/sessions/{sid}/events")
    assert r.status_code == 200, r.text
    return [e for e in r.json() if e["kind"] == "limits_changed"]


def test_create_subject_preview_start_and_estop_by_click(page: Page, app: App, screenshots: Path) -> None:
    # Tall enough to see the whole form in one viewport screenshot (a full-page
    # screenshot re-renders viser's WebGL canvas in software: seconds).
    page.set_viewport_size({"width": 1400, "height": 1750})
    open_run(page)
    # Create a subject in the page.
    page.get_by_role("button", name="New subject…").click()
    subject_code = code()
    page.get_by_label("Code (pseudonym)").fill(subject_code)
    page.get_by_label("Body mass (kg)").fill("64")
    page.get_by_label("Height (m)").fill("1.76")
    page.get_by_test_id("create-subject").click()
    expect(page.get_by_test_id("notice")).to_contain_text(f"Subject {subject_code} created")
    expect(page.locator("#subject-select option:checked")).to_contain_text(subject_code)
    # Derived plant parameters are shown and editable.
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
    expect(page.locator("#preview-plot .main-svg").first).to_be_visible()
    page.screenshot(path=str(screenshots / "01-run-preview.png"))

    before = app.session_total()
    page.get_by_test_id("start").click()
    sid = wait_running(page)
    assert app.session_total() == before + 1
    # Live numbers change.
    live = [page.get_by_test_id(k) for k in ("st-elapsed", "st-error", "st-torque", "st-angle")]
    seen = set()
    for _ in range(6):
        seen.add(tuple(loc.inner_text() for loc in live))
        page.wait_for_timeout(120)
    assert len({s[0] for s in seen}) > 1, seen  # elapsed time moves
    assert len({s[1:] for s in seen}) > 1, seen  # error / torque / angle move
    assert all(s[1] != "—" and s[2] != "—" for s in seen), seen
    expect(page.get_by_test_id("st-gains")).to_contain_text(re.compile(r"KP \d+\.\d+"))
    expect(page.get_by_test_id("st-timing")).to_contain_text("missed ticks")
    page.screenshot(path=str(screenshots / "02-live.png"))

    # E-STOP by click: the session ends e-stopped with the reason.
    page.get_by_test_id("estop").click()
    expect(page.get_by_test_id("notice")).to_contain_text("E-STOP sent (button) — accepted by the server")
    banner = page.get_by_test_id("fault-banner")
    expect(banner).to_be_visible()
    expect(banner).to_contain_text(re.compile("e-stop", re.I))
    expect(page.get_by_test_id("last-session")).to_contain_text(f"#{sid}")
    expect(page.get_by_test_id("last-session")).to_contain_text("estopped")
    session = app.session(sid)
    assert session["status"] == "estopped"
    assert session["reason"] == "e-stop (operator, e-stop port)"  # through the e-stop listener
    page.screenshot(path=str(screenshots / "03-estop-click.png"))


def test_estop_key_from_the_3d_view_while_requests_pending(page: Page, app: App, screenshots: Path) -> None:
    subject = app.create_subject(code())
    app.wait_idle()
    open_run(page, subject)
    traj_input(page, "duration_s").fill("20")
    tolerate_machine_stalls(page)
    page.get_by_test_id("start-form").click()
    sid = wait_running(page)

    # Other requests of the page hang; E-STOP must not queue behind them.
    hung: list[Route] = []
    page.route(re.compile(r"/api/trajectories/preview"), lambda route: hung.append(route))
    for _ in range(5):
        page.get_by_test_id("preview").click()
    page.wait_for_timeout(100)
    assert len(hung) >= 3, "the preview requests should be pending"
    # The key works while the embedded 3D view (the viser client) has the focus.
    page.locator("#viser-frame").click(position={"x": 80, "y": 380})
    assert page.evaluate("() => document.activeElement.id") == "viser-frame"
    page.keyboard.press("Escape")
    banner = page.get_by_test_id("fault-banner")
    expect(banner).to_be_visible()
    expect(banner).to_contain_text(re.compile("e-stop", re.I))
    page.screenshot(path=str(screenshots / "04-estop-key.png"))
    session = app.session(sid)
    assert session["status"] == "estopped", session
    assert session["reason"] == "e-stop (operator, e-stop port)"  # through the e-stop listener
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
    expect(page.get_by_test_id("last-session")).to_contain_text("stopped")
    assert app.session(sid)["status"] == "stopped"
    expect(page.get_by_test_id("fault-banner")).to_be_hidden()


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
    expect(limits_input(page, "safety.max_missed_streak")).to_have_value(str(MACHINE_STALL_STREAK))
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
    assert safety["max_missed_streak"] == MACHINE_STALL_STREAK  # the others stay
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
    for _ in range(50):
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
    page.get_by_role("button", name="New subject…").click()
    new_code = code()
    page.get_by_label("Code (pseudonym)").fill(new_code)
    page.get_by_test_id("create-subject").click()
    expect(notice).to_contain_text(f"Subject {new_code} created")
    expect(page.locator("#subject-select option:checked")).to_contain_text(new_code)

    # The page asks first; the safe answer has the focus, and Cancel deletes nothing.
    page.get_by_test_id("delete-subject").click()
    expect(confirm).to_be_visible()
    expect(confirm).to_contain_text(f"Delete subject {new_code}?")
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
    page.get_by_test_id("confirm-delete-subject").click()
    expect(notice).to_contain_text(f"Subject {new_code} deleted")
    expect(chooser.locator("option", has_text=new_code)).to_have_count(0)
    assert new_code not in [s["code"] for s in app.http.get("/api/subjects").json()]

    # A subject with a recorded session is refused, with the server's reason, and stays.
    chooser.select_option(str(recorded["id"]))
    page.get_by_test_id("delete-subject").click()
    expect(confirm).to_contain_text(f"Delete subject {recorded['code']}?")
    page.get_by_test_id("confirm-delete-subject").click()
    refusal = page.get_by_test_id("subject-delete-error")
    expect(refusal).to_contain_text(f"{recorded['code']} was not deleted")
    expect(refusal).to_contain_text("a subject with recorded sessions cannot be deleted")
    expect(refusal).to_contain_text("has 1 session(s)")  # the server's message
    expect(chooser.locator("option", has_text=recorded["code"])).to_have_count(1)
    expect(page.locator("#subject-select option:checked")).to_contain_text(recorded["code"])
    page.screenshot(path=str(screenshots / "10-delete-subject-refused.png"))
    assert app.http.get(f"/api/subjects/{recorded['id']}").status_code == 200
    assert app.http.get("/api/sessions", params={"subject_id": recorded["id"]}).json()["total"] == 1
    # Never the cascade (it would delete the recorded sessions), never a browser dialog.
    assert len(deletes) == 2, deletes
    assert not any("cascade" in url for url in deletes), deletes
    assert dialogs == []


def test_history_session_page_zoom_compare_and_csv(page: Page, app: App, screenshots: Path) -> None:
    subject = app.create_subject(code())
    first = app.run_session(subject["id"])
    second = app.run_session(subject["id"], controller={"kind": "pid", "preset": "default"})
    assert first["status"] == "completed", first
    assert second["status"] == "completed", second
    without_3d_view(page)

    page.goto("/#/history")
    page.wait_for_selector("html[data-ready]")
    table = page.get_by_test_id("history-table")
    expect(table.locator(f'tr[data-session="{first["id"]}"]')).to_be_visible()
    # Filters: subject, controller, status.
    page.select_option("#f-subject", str(subject["id"]))
    page.select_option("#f-controller", "pid")
    expect(table.locator("tbody tr")).to_have_count(1)
    expect(table.locator(f'tr[data-session="{second["id"]}"]')).to_contain_text("PID")
    page.select_option("#f-controller", "")
    page.select_option("#f-status", "completed")
    expect(table.locator("tbody tr")).to_have_count(2)
    row = table.locator(f'tr[data-session="{first["id"]}"]')
    expect(row).to_contain_text(subject["code"])
    expect(row).to_contain_text("APSMC")
    expect(row).to_contain_text("sine")
    expect(row).to_contain_text("completed")
    expect(row).to_contain_text(re.compile(r"\d\.\d{4} rad"))
    page.screenshot(path=str(screenshots / "05-history.png"))

    row.click()
    expect(page).to_have_url(re.compile(rf"#/session/{first['id']}$"))
    expect(page.get_by_test_id("sum-status")).to_have_text("completed")
    expect(page.get_by_test_id("sum-rmse")).to_contain_text("rad")
    expect(page.get_by_test_id("session-config")).to_contain_text("apsmc")
    events = page.get_by_test_id("events-table")
    expect(events).to_contain_text("start")
    expect(events).to_contain_text("end")
    plot = page.get_by_test_id("session-plot")
    expect(plot.locator(".main-svg").first).to_be_visible()
    resolution = page.get_by_test_id("plot-resolution")
    expect(resolution).to_have_attribute("data-mode", "overview")
    n_traces = page.evaluate("() => document.getElementById('session-plot').data.length")
    assert n_traces == 7

    # Zoom: the window is fetched at full resolution (1 kHz: ~300 samples in 0.3 s).
    page.evaluate("() => Plotly.relayout('session-plot', {'xaxis.range[0]': 0.5, 'xaxis.range[1]': 0.8})")
    expect(resolution).to_have_attribute("data-mode", "full")
    expect(resolution).to_contain_text("full resolution")
    n_points = page.evaluate("() => document.getElementById('session-plot').data[0].x.length")
    assert 250 <= n_points <= 350, n_points
    # Reset (double-click) goes back to the overview.
    page.evaluate("() => Plotly.relayout('session-plot', {'xaxis.autorange': true})")
    expect(resolution).to_have_attribute("data-mode", "overview")

    # Overlay of a second session.
    page.select_option("#compare-select", str(second["id"]))
    page.wait_for_function("() => document.getElementById('session-plot').data.length === 14")
    names = page.evaluate("() => document.getElementById('session-plot').data.map(t => t.name)")
    assert any(n.startswith(f"#{second['id']} ") for n in names)
    page.evaluate("() => window.scrollTo(0, 0)")
    page.screenshot(path=str(screenshots / "06-session.png"), full_page=True)

    # CSV export.
    with page.expect_download() as dl:
        page.get_by_test_id("csv-link").click()
    path = dl.value.path()
    assert path is not None
    lines = Path(path).read_text().splitlines()
    header = lines[0].split(",")
    assert "t_s" in header and "q_rad" in header
    assert len(lines) > 1500  # 2 s at 1 kHz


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
    amplitude.fill("1.2")  # centre -0.8 +/- 1.2 rad leaves the range of motion [-1.75, 0.05]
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
    amplitude.fill("0.5")
    traj_input(page, "period_s").fill("-1")
    page.get_by_test_id("start-form").click()
    expect(page.locator('[data-error-for="trajectory.period_s"]')).not_to_be_empty()
    expect(traj_input(page, "period_s")).to_have_attribute("aria-invalid", "true")
    expect(error).to_be_empty()
    assert app.session_total() == before

    # A subject the server refuses: the reason shows at the field.
    page.get_by_role("button", name="New subject…").click()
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
    page.get_by_role("button", name="New subject…").click()
    subject_code = code()
    page.get_by_label("Code (pseudonym)").fill(subject_code)
    page.get_by_test_id("create-subject").click()
    expect(page.get_by_test_id("notice")).to_contain_text(f"Subject {subject_code} created")
    auth = {"Authorization": f"Bearer {token_app.token}"}
    codes = [s["code"] for s in token_app.http.get("/api/subjects", headers=auth).json()]
    assert subject_code in codes
