"""The Device page on a server driving the emulated AK motor: profile, zeroing, the read-only check."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, expect

from tests.browser.conftest import App, ConsoleLog, open_page, run_app

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def can_app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[App]:
    with run_app(tmp_path_factory.mktemp("device-app"), "--backend", "can-emulated", "--no-viewer") as running:
        yield running


@pytest.fixture
def device_page(browser: Browser, can_app: App, console: ConsoleLog) -> Iterator[Page]:
    with open_page(browser, can_app.base_url, console) as pg:
        pg.goto("/#/device")
        expect(pg.get_by_test_id("dev-backend")).to_have_text("can-emulated")
        yield pg


def test_the_profile_is_edited_and_a_bad_value_is_shown_at_its_field(
    device_page: Page, can_app: App, console: ConsoleLog
) -> None:
    pg = device_page
    expect(pg.get_by_test_id("dev-model")).to_have_value("AK80-9")
    expect(pg.get_by_test_id("dev-capacity")).to_contain_text("18")
    pg.get_by_test_id("dev-firmware").select_option("V2.0")
    pg.get_by_test_id("dev-direction").select_option("-1")
    pg.get_by_test_id("dev-save").click()
    expect(pg.get_by_test_id("notice")).to_contain_text("saved")
    profile = can_app.http.get("/api/device").json()["profile"]
    assert (profile["firmware"], profile["direction"]) == ("V2.0", -1)
    console.allow("422")
    pg.get_by_test_id("dev-scale").fill("0")
    pg.get_by_test_id("dev-save").click()
    expect(pg.locator('[data-derr-for="torque_scale"]')).not_to_be_empty()
    expect(pg.get_by_test_id("dev-scale")).to_have_attribute("aria-invalid", "true")
    assert can_app.http.get("/api/device").json()["profile"]["torque_scale"] == 1.0
    pg.get_by_test_id("dev-scale").fill("1")
    pg.get_by_test_id("dev-direction").select_option("1")
    pg.get_by_test_id("dev-firmware").select_option("current")
    pg.get_by_test_id("dev-save").click()
    expect(pg.get_by_test_id("notice")).to_contain_text("saved")


def test_the_check_shows_live_readings_and_zeroing_updates_the_offset(
    device_page: Page, can_app: App, screenshots: Path
) -> None:
    pg = device_page
    pg.locator("#dev-check-seconds").fill("1")
    pg.get_by_test_id("dev-check").click()
    expect(pg.get_by_test_id("dev-check-status")).to_contain_text("Check done", timeout=15_000)
    expect(pg.get_by_test_id("dev-live-angle")).not_to_have_text("—")
    expect(pg.get_by_test_id("dev-live-error")).to_have_text("none")
    expect(pg.get_by_test_id("dev-live-temp")).to_contain_text("°C")
    pg.screenshot(path=str(screenshots / "device.png"), full_page=True)
    expect(pg.get_by_test_id("dev-live-angle")).to_contain_text("° flexion")
    expect(pg.get_by_test_id("dev-pose")).to_have_value("90")  # hanging straight down, in degrees of flexion
    pg.get_by_test_id("dev-pose").fill("68,75")  # as typed, decimal comma: -1.2 rad
    pg.get_by_test_id("dev-zero").click()
    expect(pg.get_by_test_id("dev-zero-status")).to_contain_text("Zeroed", timeout=15_000)
    expect(pg.get_by_test_id("dev-zero-status")).to_contain_text("69° flexion (-1.2")
    offset = can_app.http.get("/api/device").json()["profile"]["angle_offset_rad"]
    assert offset == pytest.approx(-68.75 / 180 * math.pi)
    expect(pg.get_by_test_id("dev-offset")).to_have_value(str(offset))  # whole, so saving again keeps it
    expect(pg.get_by_test_id("dev-offset-words")).to_have_text(": 69° flexion")
    expect(pg.get_by_test_id("dev-zeroed")).to_contain_text("last zeroed")
    pg.get_by_test_id("dev-save").click()
    expect(pg.get_by_test_id("notice")).to_contain_text("saved")
    assert can_app.http.get("/api/device").json()["profile"]["angle_offset_rad"] == offset
