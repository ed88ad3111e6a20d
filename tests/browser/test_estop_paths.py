"""E-STOP never waits on one path: a hung e-stop listener, and a server that answers on neither path.

The page sends E-STOP to the e-stop listener (given up after 300 ms) and to the app's
own ``/api/estop`` at once; when neither confirms within a second it covers the page
with an alarm telling the therapist to use the hardware stop.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, expect

from tests.browser.conftest import App, ConsoleLog, open_page, run_app
from tests.browser.helpers import code, open_run, serious_violations, wait_running, without_3d_view
from tests.support.processes import pid_listening_on
from tests.support.runtime import STALL_TOLERANT_SAFETY

pytestmark = pytest.mark.browser


@pytest.fixture
def own_app(tmp_path: Path) -> Iterator[App]:
    """An app of this test's own (its processes are stopped and continued here)."""
    with run_app(tmp_path, "--no-viewer") as running:
        yield running


def estop_port(app: App) -> int:
    port = app.http.get("/api/health").json()["estop_port"]
    assert isinstance(port, int)
    return port


def stop_listener(app: App) -> int:
    """SIGSTOP the process listening on the app's e-stop port; its pid (looked up again if it was just replaced)."""
    deadline = time.monotonic() + 10
    while True:
        pid = pid_listening_on(estop_port(app))
        try:
            os.kill(pid, signal.SIGSTOP)
            return pid
        except ProcessLookupError:
            assert time.monotonic() < deadline, "no e-stop listener to stop"
            time.sleep(0.1)


def post_hold(app: App, subject: dict) -> int:
    """Start a 30 s hold for ``subject`` through the API; its session id."""
    body = {
        "subject_id": subject["id"],
        "trajectory": {"kind": "hold", "duration_s": 30},
        "safety": STALL_TOLERANT_SAFETY,
    }
    r = app.http.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def assert_estopped(app: App, sid: int) -> None:
    """Wait up to 10 s for session ``sid`` to leave ``running``; it must have ended by E-STOP."""
    deadline = time.monotonic() + 10
    while app.session(sid)["status"] == "running":
        assert time.monotonic() < deadline, "the session was not stopped"
        time.sleep(0.05)
    assert app.session(sid)["status"] == "estopped"


def start_hold(app: App, page: Page) -> int:
    subject = app.create_subject(code())
    open_run(page, subject)
    sid = post_hold(app, subject)
    wait_running(page)
    return sid


@pytest.mark.realtime
@pytest.mark.alone
@pytest.mark.flaky(reruns=1)
def test_estop_is_confirmed_through_the_main_port_while_the_listener_hangs(
    browser: Browser, own_app: App, console: ConsoleLog
) -> None:
    console.allow("e-stop|estop|ERR_|Failed to fetch|abort")
    with open_page(browser, own_app.base_url, console) as page:
        without_3d_view(page)
        sid = start_hold(own_app, page)
        # plotly.js (4.8 MB) is evaluated after the page is ready and holds the page's thread
        # for 0.7-1.8 s, the press with it; this test is about the listener, so it waits.
        page.wait_for_function("() => window.Plotly !== undefined", timeout=30_000)
        listener = stop_listener(own_app)  # the port accepts connections and never answers
        try:
            pressed = time.monotonic()
            page.get_by_test_id("estop").click()
            expect(page.get_by_test_id("notice")).to_contain_text("accepted by the server", timeout=2_000)
            confirmed_s = time.monotonic() - pressed
            expect(page.get_by_test_id("estop-alarm")).to_be_hidden()
        finally:
            # The server replaces a listener hung for over a second: it may be gone already.
            with contextlib.suppress(ProcessLookupError):
                os.kill(listener, signal.SIGCONT)
        assert confirmed_s < 1.0, confirmed_s
        assert_estopped(own_app, sid)


@pytest.mark.realtime
@pytest.mark.alone
@pytest.mark.flaky(reruns=1)
def test_an_estop_that_neither_path_confirms_raises_the_full_screen_alarm(
    browser: Browser, own_app: App, console: ConsoleLog
) -> None:
    console.allow(".")  # every request fails while the server is stopped
    with open_page(browser, own_app.base_url, console) as page:
        without_3d_view(page)
        open_run(page)
        server = own_app.server_pid()
        os.killpg(server, signal.SIGSTOP)  # the server and its listener: neither answers
        try:
            page.get_by_test_id("estop").click()
            alarm = page.get_by_test_id("estop-alarm")
            expect(alarm).to_be_visible(timeout=5_000)  # 1 s on the page's clock; the figure is a benchmark's
            expect(page.get_by_test_id("estop-alarm-text")).to_contain_text("hardware stop")
            assert serious_violations(page) == []  # axe-core, on the alarm as raised
            # The E-STOP button stays usable above the alarm.
            assert page.get_by_test_id("estop").is_enabled()
            page.get_by_test_id("estop").click(timeout=2_000)
        finally:
            os.killpg(server, signal.SIGCONT)
        # Once the server answers, the alarm says so; it is dismissed by hand.
        expect(page.get_by_test_id("estop-alarm-text")).to_contain_text("confirmed", timeout=15_000)
        page.get_by_test_id("estop-alarm-dismiss").click()
        expect(page.get_by_test_id("estop-alarm")).to_be_hidden()


def test_a_restarted_estop_port_is_told_on_the_page(browser: Browser, own_app: App, console: ConsoleLog) -> None:
    with open_page(browser, own_app.base_url, console) as page:
        without_3d_view(page)
        open_run(page)
        page.wait_for_timeout(500)  # the page has read the listener's health once
        os.kill(pid_listening_on(estop_port(own_app)), signal.SIGKILL)
        banner = page.get_by_test_id("estop-port-banner")
        expect(banner).to_be_visible(timeout=15_000)
        expect(banner).to_contain_text("restarted")
        health = own_app.http.get("/api/health").json()["estop_listener"]
        assert health["state"] == "up" and health["restarts"] == 1


LONG_TASKS = """
window.__longTasksMs = [];
new PerformanceObserver((list) => {
  for (const entry of list.getEntries()) window.__longTasksMs.push(entry.duration);
}).observe({ type: "longtask", buffered: true });
"""


@pytest.mark.realtime
@pytest.mark.alone
@pytest.mark.flaky(reruns=1)
def test_a_page_opened_during_a_session_answers_estop_without_the_plot_library_in_the_way(
    browser: Browser, own_app: App, console: ConsoleLog
) -> None:
    """plotly.js held a freshly loaded page's thread 0.7-1.8 s, E-STOP with it; it now waits for the session's end."""
    sid = post_hold(own_app, own_app.create_subject(code()))
    with open_page(browser, own_app.base_url, console) as page:
        without_3d_view(page)
        page.add_init_script(LONG_TASKS)
        page.goto("/#/run")  # a refresh during the session
        page.wait_for_selector("html[data-ready]")
        wait_running(page)
        page.wait_for_timeout(3_000)  # plotly.js used to arrive and run in this time
        assert page.evaluate("typeof window.Plotly") == "undefined"
        longest_ms = max(page.evaluate("window.__longTasksMs"), default=0.0)
        assert longest_ms < 500, f"the page's thread was held {longest_ms:.0f} ms"
        page.get_by_test_id("estop").click(timeout=1_000)
        expect(page.get_by_test_id("fault-banner")).to_be_visible(timeout=2_000)
        assert_estopped(own_app, sid)
        # Once no session is live, the plots' library loads.
        page.wait_for_function("() => window.Plotly !== undefined", timeout=30_000)
