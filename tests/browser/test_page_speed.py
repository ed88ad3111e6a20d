"""Static assets compressed and cacheable; the page ready within a second on loopback."""

from __future__ import annotations

import os
import time
from typing import TYPE_CHECKING

import httpx
import pytest
from playwright.sync_api import Browser, Page

from tests.browser.conftest import ConsoleLog, open_page

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser

ASSETS = ["/vendor/plotly.min.js", "/app.js", "/style.css", "/", "/index.html"]


@pytest.mark.parametrize("path", ASSETS)
def test_assets_are_compressed_and_cacheable(app: App, path: str) -> None:
    plain = app.http.get(path, headers={"Accept-Encoding": "identity"})
    assert plain.status_code == 200
    # httpx decodes the body; the headers say how it travelled.
    r = app.http.get(path, headers={"Accept-Encoding": "gzip"})
    assert r.status_code == 200
    assert r.headers.get("content-encoding") == "gzip", r.headers
    assert int(r.headers["content-length"]) < 0.5 * len(plain.content)
    assert r.content == plain.content
    assert "max-age" in r.headers.get("cache-control", "") or "no-cache" in r.headers.get("cache-control", "")
    etag = r.headers.get("etag")
    assert etag
    again = app.http.get(path, headers={"Accept-Encoding": "gzip", "If-None-Match": etag})
    assert again.status_code == 304


def calm() -> str | None:
    """Why the machine is too busy for a timing test, or None when it is calm."""
    load_1m = os.getloadavg()[0]
    if load_1m > 1.5:
        return f"load average {load_1m:.1f} (a page-speed figure needs a calm machine)"
    t0 = time.perf_counter()
    x = 0
    for i in range(300_000):
        x += i
    spent_s = time.perf_counter() - t0
    if spent_s > 0.05:
        return f"a 300 000-step loop took {1000 * spent_s:.0f} ms (the CPU is shared)"
    return None


def test_the_page_is_ready_within_a_second(browser: Browser, app: App, console: ConsoleLog) -> None:
    busy = calm()
    if busy:
        pytest.skip(busy)
    httpx.get(f"{app.base_url}/api/health")  # the server is warm
    with open_page(browser, app.base_url, console) as page:
        first = ready_ms(page)
    with open_page(browser, app.base_url, console) as page:
        second = ready_ms(page)
    assert min(first, second) < 1000, (first, second)


def ready_ms(page: Page) -> float:
    """Milliseconds from the start of navigation until the page set ``data-ready``."""
    page.add_init_script(
        """new MutationObserver((_, obs) => {
             if (document.documentElement?.dataset.ready) { window.__readyAt = performance.now(); obs.disconnect(); }
           }).observe(document, {attributes: true, subtree: true, attributeFilter: ["data-ready"]});"""
    )
    page.goto("/#/run")
    page.wait_for_selector("html[data-ready]", timeout=30_000)
    at = page.evaluate("() => window.__readyAt ?? performance.now()")
    nav = page.evaluate("() => performance.getEntriesByType('navigation')[0].startTime")
    return float(at - nav)
