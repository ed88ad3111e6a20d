"""The pendulum-test page on the demo (simulated leg): start, swings and indices, fit, accept, over time."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from playwright.sync_api import Page, expect

from tests.browser.conftest import App, ConsoleLog
from tests.browser.helpers import AXIS_TITLES, PLOT_TIMEOUT_MS, code, open_run
from tests.support.runtime import STALL_TOLERANT_SAFETY

pytestmark = pytest.mark.browser


def test_a_pendulum_test_runs_is_identified_and_accepted_from_the_page(page: Page, app: App, screenshots: Path) -> None:
    subject = app.create_subject("PEND1", mass=58.0, height=1.72)
    app.wait_idle()
    page.goto("/#/pendulum")
    expect(page.get_by_test_id("pd-explanation")).to_contain_text("relaxation index R2")
    page.get_by_test_id("pd-subject").select_option(str(subject["id"]))
    expect(page.get_by_test_id("pd-status")).to_contain_text("No pendulum test of this patient yet")
    page.get_by_test_id("pd-trials").fill("2")
    page.get_by_test_id("pd-start_angle_rad").fill("8,6")  # degrees of flexion, typed with a comma
    page.get_by_test_id("pd-hold_s").fill("0.3")
    page.get_by_test_id("pd-max_release_s").fill("6")
    # The machine-stall tolerance of the other page tests (the checks themselves are tested elsewhere).
    page.locator("#view-pendulum summary").click()
    for name, value in STALL_TOLERANT_SAFETY.items():
        page.get_by_test_id(f"pd-{name}").fill(str(value))
    page.get_by_test_id("pd-start").click()
    status = page.get_by_test_id("pd-status")
    expect(status).to_contain_text("running", timeout=10_000)
    # The swings are drawn as they are recorded: the first one while the second trial runs.
    expect(page.get_by_test_id("pd-plot")).to_have_attribute("data-traces", "1", timeout=40_000)
    expect(status).to_contain_text("running")
    expect(status).not_to_contain_text("running", timeout=40_000)
    expect(status).to_contain_text("completed")
    session_id = int(page.url.rsplit("/", 1)[1])
    protocol = app.http.get(f"/api/sessions/{session_id}").json()["config"]["pendulum"]
    assert protocol["start_angle_rad"] == pytest.approx(-0.150, abs=0.001)  # 8.6° flexion
    r2 = float(page.get_by_test_id("pd-r2-1").inner_text())
    assert 1.3 < r2 < 1.5
    expect(page.get_by_test_id("pd-plot")).to_have_attribute("data-traces", "2", timeout=PLOT_TIMEOUT_MS)
    # Coming back to the page (a reload, or from another page) shows this test, not an empty form.
    page.goto("/#/run")
    page.goto("/#/pendulum")
    page.reload()
    expect(status).to_contain_text(f"Session {session_id} completed", timeout=10_000)
    expect(page.get_by_test_id("pd-plot")).to_have_attribute("data-traces", "2", timeout=PLOT_TIMEOUT_MS)
    page.get_by_test_id("pd-identify").click()
    fit = page.get_by_test_id("pd-fit-status")
    expect(fit).to_contain_text("VAF", timeout=60_000)
    expect(page.get_by_test_id("pd-plot")).to_have_attribute("data-traces", "4")
    k = float(page.get_by_test_id("pd-id-K").inner_text())
    assert k == pytest.approx(2.0, rel=0.05)
    # How sure: each value's 95 % interval, and the server's flags (none on this clean test) above the table.
    ident = app.http.get(f"/api/pendulum-tests/{session_id}/identifications").json()[-1]["result"]["identification"]
    half_k = float(page.get_by_test_id("pd-id-interval-K").inner_text().removeprefix("± "))
    assert half_k == pytest.approx(1.96 * ident["std_errors"]["K"], rel=0.05)
    expect(page.get_by_test_id("pd-id-flags")).to_have_count(1 if ident["flags"] else 0)
    page.screenshot(path=str(screenshots / "pendulum.png"), full_page=True)
    page.get_by_test_id("pd-accept").click()
    expect(fit).to_contain_text("Accepted", timeout=10_000)
    expect(fit).to_contain_text("identified from session")
    models = app.http.get(f"/api/subjects/{subject['id']}/models").json()
    assert [m["version"] for m in models] == [1, 2]
    assert models[-1]["provenance"].startswith("identified from session")
    expect(page.get_by_test_id("pd-accept")).to_be_disabled()
    # Over time: the test's point, and the model versions with their provenance.
    expect(page.get_by_test_id("pd-progress-plot")).to_have_attribute("data-points", "1")
    # One test on the time axis: dates on the ticks, never a scale of milliseconds.
    ticks = page.locator("#pd-progress-plot .xtick text").all_text_contents()
    assert ticks and all(re.fullmatch(r"\s*\d{1,2} \w{3} \d{4}", t) for t in ticks), ticks
    assert len(set(ticks)) == len(ticks), ticks  # a tick a day: "25 Dec 2026" read twice
    expect(page.get_by_test_id("pd-model-1")).to_contain_text("anthropometric")
    expect(page.get_by_test_id("pd-model-2")).to_contain_text("identified from session")
    expect(page.get_by_test_id("pd-model-2")).to_contain_text("current")
    # In a clinician's units: per degree, degrees of flexion, degrees per second.
    head = page.get_by_test_id("pd-models").locator("thead").inner_text()
    assert "stiffness (N·m/°)" in head and "rest angle (° flexion)" in head and "rad" not in head, head
    axes = page.evaluate(AXIS_TITLES, "pd-progress-plot")
    assert "stiffness (N·m/°)" in axes and "reflex threshold (°/s)" in axes, axes
    assert not any("rad" in a for a in axes), axes
    # The stiffness with its 95 % interval as a bar, per degree.
    bars = page.evaluate("() => document.getElementById('pd-progress-plot').data[1].error_y.array")
    assert bars == [pytest.approx(1.96 * ident["std_errors"]["K"] * math.pi / 180, rel=1e-6)]
    series = app.http.get(f"/api/subjects/{subject['id']}/passive-dynamics").json()["series"]
    assert len(series) == 1 and series[0]["accepted"]
    assert series[0]["K"] == pytest.approx(k, rel=1e-3)
    # The session's record names the model it ran with.
    page.goto(f"/#/session/{series[0]['session_id']}")
    expect(page.get_by_test_id("sum-model")).to_contain_text("version 1, anthropometric", timeout=10_000)
    # The patient's progress draws the test's R2 titled without an empty unit ("R2 (pendulum test) ()").
    page.goto(f"/#/progress/{subject['id']}")
    r2_plot = page.get_by_test_id("progress-extra-r2")
    expect(r2_plot.locator(".gtitle")).to_be_visible(timeout=PLOT_TIMEOUT_MS)
    assert not (r2_plot.locator(".gtitle").text_content() or "").strip().endswith("()")
    stiffness = page.get_by_test_id("progress-extra-stiffness_nm_per_deg")
    expect(stiffness.locator(".gtitle")).to_have_text("Passive stiffness (N·m/°)", timeout=PLOT_TIMEOUT_MS)


def test_the_test_is_for_the_current_patient_in_degrees_and_refused_in_degrees(
    page: Page, app: App, console: ConsoleLog
) -> None:
    """The patient chosen on the Run form is the test's; a start angle it cannot take is refused at
    its field, in degrees of flexion, and nothing starts."""
    subject = app.create_subject(code(), mass=70.0, height=1.75)
    app.create_subject(code(), mass=60.0, height=1.60)  # another patient, created later
    app.wait_idle()
    open_run(page, subject)
    page.goto("/#/pendulum")
    expect(page.get_by_test_id("pd-subject")).to_have_value(str(subject["id"]))
    start = page.get_by_test_id("pd-start_angle_rad")
    expect(start).to_have_value("10")  # a round default, in degrees of flexion
    before = app.http.get("/api/sessions").json()["total"]
    console.allow("422")  # the refusal below
    start.fill("80")  # below the leg's resting angle: no swing
    page.get_by_test_id("pd-start").click()
    status = page.get_by_test_id("pd-status")
    expect(status).to_have_text("Not started: correct the fields marked in red.")
    error = page.locator('#view-pendulum [data-error-for="start_angle_rad"]')
    expect(error).to_contain_text("80° flexion")
    expect(error).to_contain_text("resting angle")
    expect(start).to_have_attribute("aria-invalid", "true")
    assert "body." not in error.inner_text() and "body." not in status.inner_text()
    start.fill("8;6")
    page.get_by_test_id("pd-start").click()
    expect(error).to_have_text("is not a number")
    assert app.http.get("/api/sessions").json()["total"] == before
