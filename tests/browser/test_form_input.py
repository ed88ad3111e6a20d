"""The Run form: nothing typed is lost or silently replaced, and what does not apply is not shown."""

from __future__ import annotations

import contextlib
import math
import re
import time
from typing import TYPE_CHECKING
from urllib.parse import parse_qs, urlsplit

import pytest
from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import Page, Request, Route, expect

from tests.browser.helpers import code, open_advanced, open_run, traj_input, wait_running, without_3d_view

if TYPE_CHECKING:
    from tests.browser.conftest import App, ConsoleLog

pytestmark = pytest.mark.browser


def _run_form_of_a_new_patient(page: Page, app: App) -> int:
    """The Run form of a new patient, its advanced part open; the number of sessions so far."""
    without_3d_view(page)
    subject = app.create_subject(code())
    app.wait_idle()
    open_run(page, subject)
    open_advanced(page)
    return app.session_total()


def test_an_emptied_number_is_refused_not_replaced_by_the_preset(page: Page, app: App) -> None:
    before = _run_form_of_a_new_patient(page, app)
    kp = page.locator('[data-path="controller.kp"]')
    kp.fill("")
    page.get_by_test_id("start-form").click()
    expect(page.locator('[data-error-for="controller.kp"]')).to_contain_text("enter a value")
    expect(kp).to_have_attribute("aria-invalid", "true")
    time.sleep(0.3)
    assert app.session_total() == before
    # The same for an exercise parameter.
    kp.fill("300")
    traj_input(page, "duration_s").fill("")
    page.get_by_test_id("start-form").click()
    expect(page.locator('[data-error-for="trajectory.duration_s"]')).to_contain_text("enter a value")
    assert app.session_total() == before


def test_the_field_error_of_a_start_stays_when_the_preview_answers(page: Page, app: App) -> None:
    """An emptied exercise value, Start at once: its error stays at its field.

    The preview asked for by the edit (debounced, 250 ms) came after the click, and its
    answer cleared the exercise's errors: the page said "correct the fields marked in red"
    with no field marked. Here the preview of an earlier edit is also held until after the
    click, then answered.
    """
    before = _run_form_of_a_new_patient(page, app)
    held: list[Route] = []
    previews: list[str] = []
    page.on("request", lambda r: previews.append(r.url) if "/api/trajectories/preview" in r.url else None)
    page.route(re.compile(r"/api/trajectories/preview"), lambda route: held.append(route))
    traj_input(page, "amplitude_rad").fill("20")
    for _ in range(100):
        if held:
            break
        page.wait_for_timeout(50)
    assert held, "the preview of the amplitude should be on its way"
    asked = len(previews)
    traj_input(page, "duration_s").fill("")
    page.get_by_test_id("start-form").click()  # within the debounce of the edit above
    error = page.locator('[data-error-for="trajectory.duration_s"]')
    expect(error).to_contain_text("enter a value")
    page.unroute(re.compile(r"/api/trajectories/preview"))
    for route in held:
        with contextlib.suppress(PlaywrightError):
            route.continue_()
    page.wait_for_timeout(1000)  # past the debounce and the answer
    expect(error).to_contain_text("enter a value")
    expect(traj_input(page, "duration_s")).to_have_attribute("aria-invalid", "true")
    page.get_by_test_id("preview").click()
    expect(page.get_by_test_id("preview-status")).to_contain_text("every exercise value")
    assert len(previews) == asked, "an exercise with an empty value is not previewed"
    expect(error).to_contain_text("enter a value")
    assert app.session_total() == before
    # Filled again: the preview comes back and the error goes.
    traj_input(page, "duration_s").fill("10")
    expect(page.get_by_test_id("preview-status")).to_contain_text("stays within the range of motion")
    expect(error).to_have_text("")


def test_fields_of_another_law_are_hidden_and_not_sent(page: Page, app: App) -> None:
    without_3d_view(page)
    open_run(page)
    open_advanced(page)
    page.select_option("#ctl-kind", "pid")
    for path in (
        "controller.h_s",
        "controller.force_limit_nm",
        "controller.adaptation.kp",
        "controller.gain_limits.kp_max",
    ):
        expect(page.locator(f'[data-path="{path}"]')).to_be_hidden()
    page.select_option("#ctl-kind", "psmc")
    expect(page.locator('[data-path="controller.h_s"]')).to_be_visible()
    expect(page.locator('[data-path="controller.adaptation.kp"]')).to_be_hidden()
    page.select_option("#ctl-kind", "apsmc")
    expect(page.locator('[data-path="controller.gain_limits.kp_max"]')).to_be_visible()


def test_a_gain_limit_beyond_its_range_is_refused_at_its_field(page: Page, app: App, console: ConsoleLog) -> None:
    console.allow(r"status of 422")
    before = _run_form_of_a_new_patient(page, app)
    kp_max = page.locator('[data-path="controller.gain_limits.kp_max"]')
    kp_max.fill("1e12")
    page.get_by_test_id("start-form").click()
    expect(page.locator('[data-error-for="controller.gain_limits.kp_max"]')).to_contain_text("100000")
    expect(kp_max).to_have_attribute("aria-invalid", "true")
    time.sleep(0.3)
    assert app.session_total() == before


def test_selects_show_their_whole_text(page: Page, app: App) -> None:
    without_3d_view(page)
    open_run(page)
    open_advanced(page)
    for width, height in ((1440, 900), (1024, 768)):
        page.set_viewport_size({"width": width, "height": height})
        cut = page.evaluate(
            """() => {
              const canvas = document.createElement('canvas').getContext('2d');
              const out = [];
              for (const sel of document.querySelectorAll('#run-form select')) {
                if (!sel.offsetParent) continue;
                const style = getComputedStyle(sel);
                canvas.font = `${style.fontWeight} ${style.fontSize} ${style.fontFamily}`;
                const text = sel.options[sel.selectedIndex]?.text || '';
                const room = sel.clientWidth - parseFloat(style.paddingLeft) - parseFloat(style.paddingRight) - 16;
                if (canvas.measureText(text).width > room) out.push(`${sel.id}: ${text}`);
              }
              return out;
            }"""
        )
        assert cut == [], f"{width}x{height}: {cut}"


def test_the_patient_select_starts_on_a_patient(page: Page, app: App) -> None:
    without_3d_view(page)
    app.create_subject(code())
    app.create_subject(code())
    open_run(page)
    chooser = page.get_by_test_id("subject-select")
    expect(chooser).not_to_have_value("")
    chosen = chooser.input_value()
    assert any(str(s["id"]) == chosen for s in app.http.get("/api/subjects").json())


def _preview_centre_deg(request: Request) -> float | None:
    if "/api/trajectories/preview" not in request.url:
        return None
    values = parse_qs(urlsplit(request.url).query).get("centre_rad")
    return -math.degrees(float(values[0])) if values else None


def test_a_decimal_comma_is_read_as_people_mean_it(page: Page, app: App) -> None:
    """ "40,5" in "Middle of the swing" is 40.5° flexion, typed key by key as a therapist does.

    Before, the number input dropped the comma: "4,5" started a session at 45.0°.
    """
    without_3d_view(page)
    subject = app.create_subject(code())
    app.wait_idle()
    open_run(page, subject)
    centre = traj_input(page, "centre_rad")
    centre.fill("")
    with page.expect_request(lambda r: abs((_preview_centre_deg(r) or 0.0) - 40.5) < 1e-9, timeout=10_000):
        centre.press_sequentially("40,5")
    expect(centre).to_have_value("40,5")  # shown as typed, not rewritten
    page.get_by_test_id("start-form").click()
    sid = wait_running(page)
    app.http.post(f"/api/sessions/{sid}/stop")
    trajectory = app.session(sid)["config"]["request"]["trajectory"]
    assert math.degrees(-trajectory["centre_rad"]) == pytest.approx(40.5, abs=1e-9)
    app.wait_idle(30.0)


@pytest.mark.parametrize("typed", ["4,5,1", "1.234,5", "4;5", "45°"])
def test_a_number_that_is_not_one_is_refused_at_its_field(page: Page, app: App, typed: str) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    app.wait_idle()
    open_run(page, subject)
    before = app.session_total()
    centre = traj_input(page, "centre_rad")
    centre.fill(typed)
    page.get_by_test_id("start-form").click()
    expect(page.locator('[data-error-for="trajectory.centre_rad"]')).to_contain_text("is not a number")
    expect(centre).to_have_value(typed)
    time.sleep(0.3)
    assert app.session_total() == before


def test_a_refused_angle_is_told_in_degrees_not_radians(page: Page, app: App, console: ConsoleLog) -> None:
    """The server bounds the angle in radians (centre_rad >= -pi); the field is in degrees of flexion.

    Before, the page showed "Input should be greater than or equal to -3.141592653589793".
    """
    console.allow(r"status of 422")
    without_3d_view(page)
    subject = app.create_subject(code())
    app.wait_idle()
    open_run(page, subject)
    before = app.session_total()
    traj_input(page, "centre_rad").fill("200")
    page.get_by_test_id("start-form").click()
    slot = page.locator('[data-error-for="trajectory.centre_rad"]')
    expect(slot).to_have_text("must be at most 180°")
    time.sleep(0.3)
    assert app.session_total() == before
