"""The safety bar: E-STOP on the first screen of every page, at desk and tablet sizes, never covered."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, expect

from tests.browser.helpers import (
    PLOT_TIMEOUT_MS,
    code,
    estop_not_covered,
    every_page,
    open_run,
    wait_running,
    without_3d_view,
)
from tests.support.runtime import STALL_TOLERANT_SAFETY

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser

SIZES = [(1440, 900), (1024, 768)]


def drag_zoom(page: Page, selector: str) -> None:
    """Zoom a plotly plot with the mouse (plotly then shows its "double-click" note)."""
    box = page.locator(f"{selector} .nsewdrag").first.bounding_box()
    assert box is not None
    page.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.5)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5, steps=5)
    page.mouse.up()


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_plotly_notes_never_cover_estop(page: Page, app: App, width: int, height: int) -> None:
    without_3d_view(page)
    page.set_viewport_size({"width": width, "height": height})
    app.create_subject(code())
    open_run(page)
    expect(page.locator("#preview-plot .main-svg").first).to_be_visible(timeout=PLOT_TIMEOUT_MS)
    page.locator("#preview-plot").scroll_into_view_if_needed()
    drag_zoom(page, "#preview-plot")
    expect(page.locator(".plotly-notifier").first).to_be_attached()
    assert estop_not_covered(page) == []


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_estop_is_on_top_on_every_page(page: Page, app: App, width: int, height: int) -> None:
    without_3d_view(page)
    page.set_viewport_size({"width": width, "height": height})
    subject = app.create_subject(code())
    done = app.run_session(subject["id"], duration_s=1.0)
    for route in every_page(subject["id"], done["id"]):
        page.goto(f"/{route}")
        page.wait_for_selector("html[data-ready]")
        expect(page.get_by_test_id("estop")).to_be_in_viewport(ratio=1.0)
        for y in (0, 600, 5000):  # scrolled too
            page.evaluate(f"() => window.scrollTo(0, {y})")
            assert estop_not_covered(page) == [], route


def test_the_tablet_first_screen_holds_estop_the_live_card_and_the_angle(
    page: Page, app: App, screenshots: Path
) -> None:
    without_3d_view(page)
    page.set_viewport_size({"width": 1024, "height": 768})
    subject = app.create_subject(code())
    open_run(page, subject)
    app.wait_idle()
    body = {
        "subject_id": subject["id"],
        "trajectory": {"kind": "sine", "duration_s": 20},
        "safety": STALL_TOLERANT_SAFETY,
    }
    assert app.http.post("/api/sessions", json=body).status_code == 201
    wait_running(page)
    page.evaluate("() => window.scrollTo(0, 0)")
    expect(page.get_by_test_id("estop")).to_be_in_viewport(ratio=1.0)
    expect(page.get_by_test_id("st-state")).to_be_in_viewport(ratio=1.0)
    expect(page.get_by_test_id("bio-angle")).to_be_in_viewport(ratio=1.0)
    expect(page.get_by_test_id("live-patient")).to_be_in_viewport(ratio=1.0)
    page.screenshot(path=str(screenshots / "21-tablet-live.png"))
    assert estop_not_covered(page) == []
    page.get_by_test_id("estop").click()
    app.wait_idle()
