"""The Population page: a bad distribution shown at its row, then a small sweep run to its histograms."""

from __future__ import annotations

from pathlib import Path

import pytest
from playwright.sync_api import Page, expect

from tests.browser.conftest import App, ConsoleLog
from tests.browser.helpers import PLOT_TIMEOUT_MS

pytestmark = pytest.mark.browser


def test_a_small_sweep_from_the_page(page: Page, app: App, console: ConsoleLog, screenshots: Path) -> None:
    pg = page
    pg.goto("/#/population")
    expect(pg.get_by_test_id("pop-subject")).to_contain_text("Subject A (paper)")
    rows = pg.locator(".pop-param")
    expect(rows).to_have_count(2)
    # Each parameter in words with its unit, not its dotted name ("nonideal.actuator_delay_s").
    expect(rows.first.locator(".pop-pname option:checked")).to_have_text("Actuator delay (s)")
    names = rows.first.locator(".pop-pname option").all_text_contents()
    assert names and not [n for n in names if "." in n or "_" in n], names
    console.allow("422")
    pg.get_by_test_id("pop-cases").fill("8")
    rows.first.locator(".pop-pb").fill("-0.001")  # actuator delay: max below min
    pg.get_by_test_id("pop-run").click()
    slot = pg.locator('[data-error-for="parameters.nonideal.actuator_delay_s"]')
    expect(slot).to_contain_text("must be below max")
    expect(rows.first.locator(".pop-pname")).to_have_attribute("aria-invalid", "true")
    assert app.http.get("/api/sweeps").json() == []  # nothing started
    rows.first.locator(".pop-pb").fill("0.003")
    pg.get_by_test_id("pop-run").click()
    expect(pg.get_by_test_id("pop-results")).to_be_visible(timeout=120_000)
    expect(pg.get_by_test_id("pop-progress-text")).to_contain_text("done, 2 of 2 chunks")
    expect(pg.get_by_test_id("pop-answers")).to_contain_text("APSMC beats PSMC in")
    expect(pg.get_by_test_id("pop-hist-tracking.rmse_rad").locator(".main-svg").first).to_be_visible(
        timeout=PLOT_TIMEOUT_MS
    )
    expect(pg.get_by_test_id("pop-claims")).to_contain_text("Holds in")
    expect(pg.get_by_test_id("pop-files").get_by_role("link", name="report.md")).to_be_visible()
    expect(pg.get_by_test_id("pop-list")).to_contain_text("done")
    pg.screenshot(path=str(screenshots / "population.png"), full_page=True)
    sweep = app.http.get("/api/sweeps").json()[0]
    assert sweep["state"] == "done" and sweep["request"]["cases"] == 8
