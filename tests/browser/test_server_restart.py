"""A server that dies and comes back: the page never shows what it does not know, and recovers."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, Route, expect

from tests.browser.conftest import App, ConsoleLog, ServerProcess, open_page
from tests.browser.helpers import PLOT_TIMEOUT_MS, code, open_run, wait_running, with_3d_view, without_3d_view
from tests.support.runtime import STALL_TOLERANT_SAFETY

pytestmark = pytest.mark.browser

# The page's requests to a dead server fail, and chromium logs each one.
# ERR_SOCKET_NOT_CONNECTED: a download (plotly.js, 4.8 MB) the killed server was sending.
DEAD_SERVER = (
    r"ERR_CONNECTION_REFUSED|ERR_EMPTY_RESPONSE|ERR_CONNECTION_RESET|ERR_SOCKET_NOT_CONNECTED|status of 50[23]"
)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    proc = ServerProcess(tmp_path_factory.mktemp("restart"))
    proc.start()
    try:
        yield proc
    finally:
        proc.close()


@pytest.fixture
def live_app(server: ServerProcess) -> App:
    """The server, started again if a test before killed it."""
    if server.proc is None or server.proc.poll() is not None:
        return server.start()
    return App(base_url=str(server.http.base_url).rstrip("/"), http=server.http, log_path=server.log_path)


@pytest.fixture
def rpage(browser: Browser, live_app: App, console: ConsoleLog) -> Iterator[Page]:
    console.allow(DEAD_SERVER)
    with open_page(browser, live_app.base_url, console) as pg:
        yield pg


def test_a_dead_server_is_never_shown_as_running(rpage: Page, live_app: App, server: ServerProcess) -> None:
    page = rpage
    without_3d_view(page)
    subject = live_app.create_subject(code())
    open_run(page, subject)
    body = {
        "subject_id": subject["id"],
        "trajectory": {"kind": "hold", "duration_s": 30},
        "safety": STALL_TOLERANT_SAFETY,
    }
    assert live_app.http.post("/api/sessions", json=body).status_code == 201
    wait_running(page)
    expect(page.get_by_test_id("bar-state")).to_contain_text("running")
    server.kill()
    expect(page.get_by_test_id("conn-banner")).to_be_visible(timeout=5_000)
    # Not a green "running" beside the banner: the page does not know the state.
    expect(page.get_by_test_id("bar-state")).not_to_contain_text("running")
    expect(page.get_by_test_id("bar-state")).not_to_have_class(re.compile("state-running"))
    expect(page.get_by_test_id("st-state")).not_to_have_text("running")
    expect(page.get_by_test_id("st-state")).to_contain_text(re.compile("unknown", re.I))
    # Back: the session the dead server left is aborted, and the page says what it knows.
    server.start()
    expect(page.get_by_test_id("conn")).to_have_text("live", timeout=15_000)
    expect(page.get_by_test_id("bar-state")).not_to_contain_text("running")


def test_an_unreachable_estop_message_clears_when_the_page_reconnects(
    rpage: Page, live_app: App, server: ServerProcess
) -> None:
    page = rpage
    without_3d_view(page)
    open_run(page)
    server.kill()
    expect(page.get_by_test_id("conn-banner")).to_be_visible(timeout=5_000)
    page.get_by_test_id("estop").click()
    notice = page.get_by_test_id("notice")
    expect(notice).to_contain_text("could not reach the server", timeout=15_000)
    server.start()
    expect(page.get_by_test_id("conn")).to_have_text("live", timeout=15_000)
    expect(notice).not_to_contain_text("could not reach the server")


@pytest.mark.alone
def test_the_3d_view_reconnects_after_a_restart(rpage: Page, live_app: App, server: ServerProcess) -> None:
    page = rpage
    with_3d_view(page)
    open_run(page)
    page.wait_for_selector("#viser-frame[data-loaded]", state="attached", timeout=30_000)
    wait_for_viewer_clients(live_app, 1)
    server.kill()
    expect(page.get_by_test_id("conn-banner")).to_be_visible(timeout=5_000)
    restarted = server.start()
    expect(page.get_by_test_id("conn")).to_have_text("live", timeout=15_000)
    # The new server's viser has the page's view connected again, without a reload.
    wait_for_viewer_clients(restarted, 1, timeout_s=30.0)
    assert page.evaluate("() => performance.getEntriesByType('navigation').length") == 1


def wait_for_viewer_clients(app: App, n: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        viewer = app.http.get("/api/status").json().get("viewer", {})
        if viewer.get("clients", 0) >= n:
            return
        assert time.monotonic() < deadline, f"viser has {viewer.get('clients')} client(s), expected {n}"
        time.sleep(0.2)


def test_screens_of_a_lost_connection(rpage: Page, live_app: App, server: ServerProcess, screenshots: Path) -> None:
    page = rpage
    without_3d_view(page)
    open_run(page)
    server.kill()
    expect(page.get_by_test_id("conn-banner")).to_be_visible(timeout=5_000)
    page.screenshot(path=str(screenshots / "20-connection-lost.png"))
    server.start()


def test_a_preview_asked_for_while_the_server_is_away_is_drawn_when_it_is_back(
    rpage: Page, live_app: App, server: ServerProcess
) -> None:
    """The server died before the Run form's preview was answered: it is asked again on reconnection.

    Before, "Preview failed: Failed to fetch" stayed until the therapist pressed "Update preview".
    """
    page = rpage
    without_3d_view(page)
    page.route("**/api/trajectories/preview*", lambda route: route.abort("connectionrefused"))
    open_run(page)
    expect(page.locator("#preview-status")).to_contain_text("Preview failed", timeout=10_000)
    server.kill()
    expect(page.get_by_test_id("conn-banner")).to_be_visible(timeout=5_000)
    page.unroute("**/api/trajectories/preview*")
    server.start()
    expect(page.get_by_test_id("conn")).to_have_text("live", timeout=15_000)
    expect(page.locator("#preview-status")).to_contain_text("stays within", timeout=15_000)
    expect(page.locator("#preview-plot .main-svg").first).to_be_visible(timeout=PLOT_TIMEOUT_MS)


def test_a_plot_library_download_cut_by_a_dying_server_is_tried_again_when_it_is_back(
    rpage: Page, live_app: App, server: ServerProcess
) -> None:
    """The server died while sending plotly.js: the preview waiting for it is drawn once it is back.

    Before, the cut download left "Plot library not available" in the preview for good (a
    fresh-clone CI run met such a cut download, as ERR_SOCKET_NOT_CONNECTED).
    """
    page = rpage
    without_3d_view(page)
    held: list[Route] = []

    def hold_the_first(route: Route) -> None:
        if not held:
            held.append(route)  # answered below, once the server is dead
        else:
            route.continue_()

    page.route("**/vendor/plotly.min.js", hold_the_first)
    open_run(page)
    expect(page.locator("#preview-status")).to_contain_text("stays within", timeout=15_000)
    assert held, "the page never asked for plotly.js"
    server.kill()
    held[0].abort("connectionreset")
    expect(page.get_by_test_id("conn-banner")).to_be_visible(timeout=5_000)
    page.wait_for_timeout(3_000)  # the page tries again while the server is away
    expect(page.locator("#preview-plot")).not_to_contain_text("not available")
    server.start()
    expect(page.get_by_test_id("conn")).to_have_text("live", timeout=15_000)
    expect(page.locator("#preview-plot .main-svg").first).to_be_visible(timeout=PLOT_TIMEOUT_MS)
    expect(page.locator("#preview-plot")).not_to_contain_text("not available")
