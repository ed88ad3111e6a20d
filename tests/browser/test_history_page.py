"""The History page and a session's page: filters, plots at full resolution when zoomed, overlay, CSV."""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, expect

from tests.browser.helpers import (
    AXIS_TITLES,
    PLOT_TIMEOUT_MS,
    code,
    without_3d_view,
)

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser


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
    # Every status the server names is offered, in its words (the page lists none of its own).
    endings = app.http.get("/api/vocabulary").json()["endings"]
    offered = page.locator("#f-status option").evaluate_all("os => os.map(o => [o.value, o.textContent])")
    assert offered[1:] == [[status, words["short"]] for status, words in endings.items()]
    assert {"estopped", "refused"} <= set(endings)
    page.select_option("#f-status", "completed")
    expect(table.locator("tbody tr")).to_have_count(2)
    row = table.locator(f'tr[data-session="{first["id"]}"]')
    expect(row).to_contain_text(subject["code"])
    expect(row).to_contain_text("APSMC")
    expect(row).to_contain_text("Knee swing")
    expect(row).to_contain_text("Completed")
    expect(row).to_contain_text(re.compile(r"\d\.\d{2}°"))
    page.screenshot(path=str(screenshots / "05-history.png"))

    row.click()
    expect(page).to_have_url(re.compile(rf"#/session/{first['id']}$"))
    expect(page.get_by_test_id("sum-outcome")).to_have_text("Completed")
    expect(page.get_by_test_id("sum-tracking-error-rmse-")).to_contain_text("°")
    # The engineer's values (the loop's ticks, the law, the model's J and tau_g) are folded away.
    expect(page.get_by_test_id("sum-loop")).to_be_hidden()
    expect(page.get_by_test_id("sum-control-law")).to_be_hidden()
    page.get_by_test_id("session-engineering").locator("summary").click()
    expect(page.get_by_test_id("sum-loop")).to_contain_text("ticks")
    expect(page.get_by_test_id("sum-loop")).to_be_visible()
    expect(page.get_by_test_id("session-config")).to_contain_text("APSMC")
    events = page.get_by_test_id("events-table")
    expect(events).to_contain_text("Session started")
    expect(events).to_contain_text("Session ended")
    plot = page.get_by_test_id("session-plot")
    expect(plot.locator(".main-svg").first).to_be_visible(timeout=PLOT_TIMEOUT_MS)
    resolution = page.get_by_test_id("plot-resolution")
    expect(resolution).to_have_attribute("data-mode", "overview")
    traces = "() => document.getElementById('session-plot').data.map(t => t.name)"
    # The knee against its target, the error and the assistance; the gains are an engineer's.
    assert page.evaluate(traces) == ["target", "knee", "error", "torque"]
    assert page.evaluate(AXIS_TITLES, "session-plot") == ["flexion (°)", "error (°)", "assistance (N·m)"]
    page.get_by_test_id("plot-gains").check()
    page.wait_for_function("() => document.getElementById('session-plot').data.length === 7")
    assert page.evaluate(traces)[4:] == ["Kp", "Ki", "Kd"]
    page.get_by_test_id("plot-gains").uncheck()
    page.wait_for_function("() => document.getElementById('session-plot').data.length === 4")

    # Zoom: the window is fetched at full resolution (1 kHz: ~300 samples in 0.3 s).
    page.evaluate("() => Plotly.relayout('session-plot', {'xaxis.range[0]': 0.5, 'xaxis.range[1]': 0.8})")
    expect(resolution).to_have_attribute("data-mode", "full")
    expect(resolution).to_contain_text("full resolution")
    n_points = page.evaluate("() => document.getElementById('session-plot').data[0].x.length")
    assert 250 <= n_points <= 350, n_points
    # Reset (double-click) goes back to the overview.
    page.evaluate("() => Plotly.relayout('session-plot', {'xaxis.autorange': true})")
    expect(resolution).to_have_attribute("data-mode", "overview")

    # Overlay of a second session, chosen by its patient, date, exercise and ending in words.
    choice = page.locator(f'#compare-select option[value="{second["id"]}"]')
    expect(choice).to_contain_text("Completed")
    assert "(completed)" not in choice.inner_text() and "APSMC" not in choice.inner_text()
    page.select_option("#compare-select", str(second["id"]))
    page.wait_for_function("() => document.getElementById('session-plot').data.length === 8")
    names = page.evaluate("() => document.getElementById('session-plot').data.map(t => t.name)")
    assert any(n.startswith(f"#{second['id']} ") for n in names)
    page.evaluate("() => window.scrollTo(0, 0)")
    page.screenshot(path=str(screenshots / "06-session.png"), full_page=True)

    # CSV export.
    with page.expect_download() as dl:
        page.get_by_test_id("csv-link").click()
    path = dl.value.path()
    assert path is not None
    lines = [line for line in Path(path).read_text().splitlines() if not line.startswith("#")]
    header = lines[0].split(",")
    assert "t_s" in header and "q_rad" in header
    assert len(lines) > 1500  # 2 s at 1 kHz
