"""The live card's state is true at every instant: starting, running, bringing the leg to rest, each ending.

Reproduces what a therapist saw: after Stop the card said "running" with time left for
the 6-8 s the leg took to come to rest; a stop at repetition 1 went on counting; on
completion the state read "idle"; no "starting" after Start; a safety stop's state
stayed in the top bar of every page; the knee's number stayed as if measured.
"""

from __future__ import annotations

import re
import time
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, expect

from tests.browser.helpers import code, open_run, tolerate_machine_stalls, traj_input, wait_running, without_3d_view
from tests.support.runtime import STALL_TOLERANT_SAFETY

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser

RECORD_STATES = """() => {
  window.__states = [];
  const el = document.querySelector('[data-testid="st-state"]');
  const note = () => { const t = el.textContent; if (window.__states.at(-1) !== t) window.__states.push(t); };
  note();
  new MutationObserver(note).observe(el, { childList: true, characterData: true, subtree: true });
}"""


def test_start_stop_and_rest_are_each_said_and_repetitions_stop_at_the_stop(page: Page, app: App) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    open_run(page, subject)
    page.select_option("#traj-kind", "sine")
    traj_input(page, "period_s").fill("2")
    traj_input(page, "duration_s").fill("20")
    tolerate_machine_stalls(page)
    page.evaluate(RECORD_STATES)
    page.get_by_test_id("start").click()
    session_id = wait_running(page)
    reps = page.get_by_test_id("live-reps")
    expect(reps).to_have_text("1 of 10", timeout=15_000)
    page.get_by_test_id("stop").click()
    card = page.get_by_test_id("st-state")
    expect(card).to_have_text("bringing the leg to rest", timeout=5_000)
    expect(page.get_by_test_id("live-remaining")).to_have_text("—")
    expect(reps).to_have_text("1 of 10")
    expect(page.get_by_test_id("bar-state")).to_contain_text("bringing the leg to rest")
    # The wind-down lasts seconds; the count stays what the exercise did.
    page.wait_for_timeout(1500)
    assert reps.inner_text() == "1 of 10"
    expect(card).to_have_text("Stopped by the operator", timeout=20_000)
    expect(reps).to_have_text("1 of 10")
    expect(page.locator(".bio-numbers")).to_have_class(re.compile(r"\bstale\b"))
    states = page.evaluate("window.__states")
    assert "starting…" in states and "running" in states, states
    assert states.index("starting…") < states.index("running") < states.index("bringing the leg to rest"), states
    assert states[-1] == "Stopped by the operator", states
    assert "idle" not in states[states.index("starting…") :], states  # on completion it read "idle"
    status = app.http.get("/api/status").json()
    assert status["session_id"] == session_id and status["ending"] == "stopped"


def test_a_completed_session_says_completed_and_a_safety_stop_stays_on_its_pages(page: Page, app: App) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    done = app.run_session(subject["id"], duration_s=1.0)
    open_run(page, subject)
    card = page.get_by_test_id("st-state")
    expect(card).to_have_text("Completed", timeout=10_000)
    body = {"subject_id": subject["id"], "trajectory": {"kind": "hold", "duration_s": 30}}
    r = app.http.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    sid = wait_running(page)
    assert app.http.post("/api/estop").status_code == 202
    bar = page.get_by_test_id("bar-state")
    expect(bar).to_contain_text("E-STOPPED", timeout=10_000)
    app.wait_idle()
    expect(bar).to_contain_text("E-STOPPED")
    # Elsewhere the device is idle: nothing latches it; the ending stays with its session.
    page.goto("/#/history")
    expect(bar).to_have_text("state: idle")
    expect(bar).to_have_attribute("title", re.compile(f"Session #{sid}: Ended by E-STOP"))
    page.goto(f"/#/session/{done['id']}")
    expect(bar).to_have_text("state: idle")
    page.goto(f"/#/session/{sid}")
    expect(bar).to_contain_text("E-STOPPED")
    page.goto("/#/run")
    expect(bar).to_contain_text("E-STOPPED")
    expect(card).to_contain_text("E-STOPPED")


SLOW_MESSAGES = """
// Once the test says so, every telemetry message costs the page's main thread 60 ms (at
// most 16 a second, of 50): a page on a busy bedside computer, reproduced exactly.
const Native = window.WebSocket;
window.WebSocket = class extends Native {
  constructor(...args) {
    super(...args);
    this.addEventListener("message", () => {
      const t = performance.now();
      while (window.__slowTelemetry && performance.now() - t < 60) {}
    });
  }
};
"""


def test_a_page_too_busy_to_read_every_message_still_shows_the_state_as_it_is(page: Page, app: App) -> None:
    # Beside two CPU-bound programs the bar still said "running" 5 s after a Stop: the
    # server's 50 Hz messages waited in the socket's buffers for a page that read fewer.
    # With this page reproduced, it did not even show the session running within 10 s.
    without_3d_view(page)
    page.add_init_script(SLOW_MESSAGES)
    subject = app.create_subject(code())
    open_run(page, subject)
    page.evaluate("window.__slowTelemetry = true")
    trajectory = {"kind": "sine", "duration_s": 30}
    body = {"subject_id": subject["id"], "trajectory": trajectory, "safety": STALL_TOLERANT_SAFETY}
    r = app.http.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    sid = wait_running(page)
    page.wait_for_timeout(6000)  # without flow control the page would now be about 4 s behind
    t0 = time.monotonic()
    page.keyboard.press("Escape")
    while app.http.get("/api/status").json()["state"] == "running":
        assert time.monotonic() - t0 < 1.0, "the page's E-STOP did not reach the server within 1 s"
        time.sleep(0.01)
    expect(page.get_by_test_id("bar-state")).to_contain_text("E-STOPPED", timeout=1500)
    app.wait_idle()
    assert app.session(sid)["status"] == "estopped"
