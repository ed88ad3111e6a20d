"""Helpers shared by the browser tests: opening the Run page, its fields, waiting on states."""

from __future__ import annotations

import re
import time
import uuid
from pathlib import Path

from playwright.sync_api import Frame, Locator, Page, Response, expect

from tests.support.runtime import MACHINE_STALL_S


def code() -> str:
    """A fresh pseudonymous patient code."""
    return f"T{uuid.uuid4().hex[:6]}"


def without_3d_view(page: Page) -> None:
    """Open the page with its "show 3D view" switch off (kept in localStorage).

    For tests that do not look at the live view: on a 2-CPU runner viser's
    software-rendered WebGL costs seconds per screenshot and competes with the control
    loop. The tests of the 3D view keep the real viser client.
    """
    page.add_init_script("localStorage.setItem('orthosis_3d_view', 'off')")


def with_3d_view(page: Page) -> None:
    """Open the page with its "show 3D view" switch on, whatever the default."""
    page.add_init_script("localStorage.setItem('orthosis_3d_view', 'on')")


def viser_frame(page: Page) -> Frame:
    """The embedded viser client's frame, once loaded and drawing (its canvas is there).

    Input sent to the frame before its script has run waits for the frame's renderer, so
    the tests that click into the view wait for this first.
    """
    page.wait_for_selector("#viser-frame[data-loaded]", state="attached", timeout=30_000)
    deadline = time.monotonic() + 20
    while True:
        frames = [f for f in page.frames if re.search(r"/viser/", f.url)]
        if frames:
            frame = frames[0]
            frame.wait_for_selector("canvas", timeout=20_000)
            return frame
        assert time.monotonic() < deadline, [f.url for f in page.frames]
        time.sleep(0.1)


def every_page(subject_id: int, session_id: int) -> tuple[str, ...]:
    """The route of every page, with a patient's progress and a session's record."""
    return (
        "#/run",
        "#/patients",
        "#/history",
        f"#/session/{session_id}",
        f"#/progress/{subject_id}",
        "#/device",
        "#/pendulum",
        "#/population",
    )


def open_run(page: Page, subject: dict | None = None) -> None:
    """The Run page, ready and live; ``subject`` chosen when given."""
    page.goto("/#/run")
    page.wait_for_selector("html[data-ready]")
    expect(page.get_by_test_id("conn")).to_have_text("live")
    if subject is not None:
        page.select_option("#subject-select", str(subject["id"]))


def open_advanced(page: Page) -> None:
    """Open the "Advanced" part of the Run form (laws, gains, limits), if closed."""
    details = page.locator("#advanced")
    if details.count() and details.get_attribute("open") is None:
        details.locator("summary").first.click()


def traj_input(page: Page, name: str) -> Locator:
    """The input of a trajectory parameter (``name`` as in the API, e.g. ``duration_s``)."""
    return page.locator(f'#traj-fields input[data-path="trajectory.{name}"]')


def tolerate_machine_stalls(page: Page) -> None:
    """Enter the missed-deadline tolerance in the page's own safety-limit field."""
    # Opened from a script: a precondition of the test, not what it looks at.
    page.locator("#advanced").evaluate("d => { d.open = true; }")
    page.locator("#safety-details").evaluate("d => { d.open = true; }")
    page.locator('[data-path="safety.max_stall_s"]').fill(str(MACHINE_STALL_S))


def wait_running(page: Page) -> int:
    """Wait until the live card shows a running session; its id."""
    expect(page.get_by_test_id("st-state")).to_have_text("running", timeout=10_000)
    return int(page.get_by_test_id("st-session").inner_text().lstrip("#"))


def estop_not_covered(page: Page) -> list[str]:
    """Points of the E-STOP button where another element is on top (empty: never covered)."""
    return page.evaluate(
        """() => {
          const b = document.getElementById('btn-estop').getBoundingClientRect();
          const pts = [];
          for (const fx of [0.05, 0.5, 0.95]) for (const fy of [0.05, 0.5, 0.95]) {
            pts.push([b.left + fx * b.width, b.top + fy * b.height]);
          }
          const bad = [];
          for (const [x, y] of pts) {
            const top = document.elementFromPoint(x, y);
            const what = top ? top.outerHTML.slice(0, 80) : 'nothing';
            if (!top || !top.closest('#btn-estop')) bad.push(`${x.toFixed(0)},${y.toFixed(0)}: ${what}`);
          }
          return bad;
        }"""
    )


PLOT_TIMEOUT_MS = 30_000

AXIS_TITLES = """(id) => {
  const l = document.getElementById(id).layout;
  return Object.keys(l).filter((k) => k.startsWith("yaxis")).sort().map((k) => l[k].title.text);
}"""
"""JavaScript for ``page.evaluate(AXIS_TITLES, plot_id)``: the titles of a drawn plot's y axes, in order."""
"""Longest wait for a plot: plotly.js (4.8 MB) is loaded once the page knows no session runs
and evaluated in 0.7-1.8 s on a quiet machine, several seconds beside busy programs (its
speed is the page benchmark's figure, not these tests')."""

ESTOP_REASONS = ("e-stop (operator, e-stop port)", "e-stop (operator)")
"""The page sends E-STOP to the e-stop port and the main port at once: whichever reaches the loop first names it."""


AXE = Path(__file__).parent / "vendor" / "axe.min.js"
"""axe-core 4.14.1 (Deque Systems, MPL-2.0; its licence beside it), from npm's package
``axe-core-4.14.1.tgz`` (sha256 e6b0ce02b84d892e2e33e403485e7f3d6c29e2be6df65daf44d89ba564139745),
injected as it is."""


def serious_violations(page: Page) -> list[str]:
    """axe-core's critical and serious violations on the page as it is now ("rule (impact): nodes")."""
    if not page.evaluate("() => typeof window.axe !== 'undefined'"):
        page.add_script_tag(path=str(AXE))
    return page.evaluate(
        """async () => {
          const result = await axe.run(document, { resultTypes: ["violations"] });
          return result.violations
            .filter((v) => v.impact === "critical" || v.impact === "serious")
            .map((v) => `${v.id} (${v.impact}): ${v.nodes.slice(0, 3).map((n) => n.target.join(" ")).join(" | ")}`);
        }"""
    )


def listener_answers(page: Page) -> list[int]:
    """The statuses of the e-stop listener's answers to this page, as they come (collect before pressing)."""
    statuses: list[int] = []

    def seen(response: Response) -> None:
        if response.url.endswith("/api/estop") and response.request.method == "POST" and ":" in response.url[8:]:
            port = response.url.split("/")[2].rsplit(":", 1)[-1]
            page_port = page.url.split("/")[2].rsplit(":", 1)[-1]
            if port != page_port:
                statuses.append(response.status)

    page.on("response", seen)
    return statuses
