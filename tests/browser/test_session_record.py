"""A recorded session in words: its configuration, its events, its export with metadata."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, expect

from sessions.export import read_metadata
from tests.browser.helpers import code, open_run, wait_running, without_3d_view
from tests.support.runtime import STALL_TOLERANT_SAFETY

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser

SNAKE_CASE = re.compile(r"\b[a-z]+(?:_[a-z0-9]+)+\b")


@pytest.fixture(scope="module")
def recorded(app: App) -> dict:
    subject = app.create_subject(code())
    return app.run_session(subject["id"], duration_s=1.5)


def test_events_and_configuration_are_shown_in_words(page: Page, app: App, recorded: dict) -> None:
    without_3d_view(page)
    page.goto(f"/#/session/{recorded['id']}")
    page.wait_for_selector("html[data-ready]")
    events = page.get_by_test_id("events-table")
    expect(events).to_contain_text("Session started")
    expect(events).to_contain_text(re.compile("Exercise over|Session ended", re.I))
    text = events.inner_text()
    assert "{" not in text and '"' not in text, text  # no raw JSON
    config = page.get_by_test_id("session-config")
    expect(config).to_contain_text("Exercise")
    expect(config).to_contain_text("Largest assistance torque")
    visible = config.inner_text()
    assert not SNAKE_CASE.findall(visible), SNAKE_CASE.findall(visible)
    # The control law and its starting gains are an engineer's: folded (they read in front).
    assert "Starting gains" not in visible and "Kp " not in visible, visible
    page.get_by_test_id("config-engineering").locator("summary").click()
    expect(page.get_by_test_id("config-engineering")).to_contain_text("Starting gains")
    expect(page.get_by_test_id("config-engineering")).to_contain_text("Control law")


def test_the_csv_has_the_error_and_its_metadata(page: Page, app: App, recorded: dict) -> None:
    without_3d_view(page)
    page.goto(f"/#/session/{recorded['id']}")
    page.wait_for_selector("html[data-ready]")
    with page.expect_download() as dl:
        page.get_by_test_id("csv-link").click()
    path = dl.value.path()
    assert path is not None
    lines = Path(path).read_text().splitlines()
    meta = [line for line in lines if line.startswith("#")]
    data = [line for line in lines if not line.startswith("#")]
    header = data[0].split(",")
    assert "error_rad" in header
    rows = [dict(zip(header, line.split(","), strict=True)) for line in data[1:100]]
    for row in rows:
        assert float(row["error_rad"]) == pytest.approx(float(row["q_des_rad"]) - float(row["q_rad"]), abs=1e-6)
    text = "\n".join(meta)
    assert f'# session: "{recorded["id"]}"' in text
    assert f'# patient: "{recorded["subject_code"]}"' in text
    assert '# outcome: "completed"' in text
    assert '# control law: "apsmc"' in text
    assert json.loads(read_metadata(meta)["safety limits"])["tracking_error_limit_rad"] > 0


def test_the_live_card_names_the_patient_and_the_exercise(page: Page, app: App, screenshots: Path) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    open_run(page, subject)
    app.wait_idle()
    body = {
        "subject_id": subject["id"],
        "trajectory": {"kind": "sine", "period_s": 2.0, "duration_s": 20},
        "safety": STALL_TOLERANT_SAFETY,
    }
    assert app.http.post("/api/sessions", json=body).status_code == 201
    wait_running(page)
    live = page.locator('section[aria-labelledby="live-h"]')
    expect(live).to_contain_text(subject["code"])
    expect(live).to_contain_text(re.compile("knee swing", re.I))
    expect(page.get_by_test_id("live-reps")).to_contain_text(re.compile(r"\d+ of 10"))
    expect(page.get_by_test_id("live-remaining")).to_contain_text(re.compile(r"0:1\d|0:0\d"))
    expect(page.get_by_test_id("bio-angle")).to_contain_text("°")
    page.get_by_test_id("patient-view").click()
    expect(page.locator("body")).to_have_class(re.compile("patient-view"))
    page.screenshot(path=str(screenshots / "22-biofeedback.png"))
    page.get_by_test_id("patient-view").click()
    page.get_by_test_id("stop").click()
    app.wait_idle()


def test_the_leg_is_identified_from_the_session_and_accepted(
    page: Page, app: App, recorded: dict, screenshots: Path
) -> None:
    without_3d_view(page)
    page.goto(f"/#/session/{recorded['id']}")
    page.wait_for_selector("html[data-ready]")
    status = page.get_by_test_id("sid-status")
    page.get_by_test_id("sid-start").click()
    expect(status).to_have_attribute("data-state", re.compile("done|refused|failed"), timeout=60_000)
    text = status.inner_text()
    assert status.get_attribute("data-state") == "done", text
    expect(status).to_contain_text("scale from the tracking session")
    expect(status).to_contain_text("The torque acted 0 ms after it was written (estimated).")
    # The simulated leg is the patient's current model: the identified values match it.
    for name in ("J", "tau_g", "B", "K"):
        identified = float(page.get_by_test_id(f"sid-id-{name}").inner_text())
        current = float(page.get_by_test_id(f"sid-id-current-{name}").inner_text())
        assert identified == pytest.approx(current, rel=0.02), name
    page.get_by_test_id("session-identify").screenshot(path=str(screenshots / "session-identify.png"))
    page.get_by_test_id("sid-accept").click()
    expect(status).to_contain_text(f"identified from tracking session {recorded['id']}", timeout=10_000)
    expect(page.get_by_test_id("sid-accept")).to_be_disabled()
    models = app.http.get(f"/api/subjects/{recorded['subject_id']}/models").json()
    assert models[-1]["current"] and models[-1]["source_session_id"] == recorded["id"]
    assert models[-1]["provenance"].startswith(f"identified from tracking session {recorded['id']} on ")
