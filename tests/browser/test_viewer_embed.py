"""The embedded 3D view: it cannot stall the page or E-STOP, it is framed on the leg, its panel folded away.

The view's own timing under load is measured by ``benchmarks/page_responsiveness.py``;
these tests check the behaviour: the page's main thread runs while the view's is busy.
"""

from __future__ import annotations

import io
import re
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
from matplotlib import image as mpimg
from playwright.sync_api import Page, expect

from tests.browser.helpers import (
    ESTOP_REASONS,
    code,
    listener_answers,
    open_run,
    viser_frame,
    wait_running,
    with_3d_view,
)
from tests.support.runtime import STALL_TOLERANT_SAFETY

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = [pytest.mark.browser, pytest.mark.alone]

BUSY_MS = 4000


def start_hold(page: Page, app: App, subject: dict) -> int:
    """Start a 30 s hold of ``subject`` over REST once the loop is idle; its id, once the page shows it running."""
    app.wait_idle()
    body = {
        "subject_id": subject["id"],
        "trajectory": {"kind": "hold", "duration_s": 30},
        "safety": STALL_TOLERANT_SAFETY,
    }
    r = app.http.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    wait_running(page)
    return int(r.json()["id"])


PONG_SCRIPT = """() => { window.addEventListener("message", (e) => {
    if (e.data === "orthosis-ping") e.source.postMessage("orthosis-pong", "*"); }); }"""
"""Makes the view answer a ping from the page: an unanswered ping means its thread is busy."""

PING_SCRIPT = """async ([wantBusy, waitMs]) => {
  const frame = document.querySelector("#viser-frame").contentWindow;
  const deadline = Date.now() + 20000;
  while (Date.now() < deadline) {
    const answered = await new Promise((resolve) => {
      const on = (e) => {
        if (e.data === "orthosis-pong") { window.removeEventListener("message", on); resolve(true); }
      };
      window.addEventListener("message", on);
      frame.postMessage("orthosis-ping", "*");
      setTimeout(() => { window.removeEventListener("message", on); resolve(false); }, waitMs);
    });
    if (answered !== wantBusy) return true;
    await new Promise((r) => setTimeout(r, 50));
  }
  return false;
}"""
"""Waits (up to 20 s) until the view is busy (a ping unanswered for ``waitMs``) or idle (answered within it)."""


def test_a_busy_3d_view_does_not_hold_up_the_page_or_estop(page: Page, app: App) -> None:
    with_3d_view(page)
    subject = app.create_subject(code())
    open_run(page, subject)
    frame = viser_frame(page)
    frame.evaluate(PONG_SCRIPT)
    sid = start_hold(page, app, subject)
    # The view idle first (its own loading and drawing done), then made busy with a long
    # task (as rendering in software is); the page waits until the view stops answering.
    assert page.evaluate(PING_SCRIPT, [False, 250]), "the 3D view never became idle"
    frame.evaluate(
        f"""() => {{ setTimeout(() => {{
              window.__busyStart = Date.now();
              const t = Date.now(); while (Date.now() - t < {BUSY_MS}) {{}}
              window.__busyEnd = Date.now();
            }}, 0); }}"""
    )
    assert page.evaluate(PING_SCRIPT, [True, 500]), "the 3D view never became busy"
    # One more ping, timed by the page: its answer comes only once the view's thread is free
    # again, so an answer after the stop's confirmation shows the view did not answer the
    # whole time (whether its own drawing or the task kept it busy).
    page_now = page.evaluate(
        """() => { window.__pongAt = undefined;
            window.addEventListener("message", (e) => {
              if (e.data === "orthosis-pong" && window.__pongAt === undefined) window.__pongAt = Date.now(); });
            document.querySelector("#viser-frame").contentWindow.postMessage("orthosis-ping", "*");
            return Date.now(); }"""
    )
    # The page answers and E-STOP goes out while the view is still busy.
    page.get_by_test_id("estop").click()
    app_state = app.wait_idle(5.0)
    answered_at = page.evaluate("() => Date.now()")
    page.wait_for_function("() => window.__pongAt !== undefined", timeout=30_000)
    pong_at = page.evaluate("() => window.__pongAt")
    frame.wait_for_function("() => window.__busyEnd !== undefined", timeout=30_000)
    assert app_state["state"] == "estopped"
    assert app.session(sid)["status"] == "estopped"
    assert page_now <= answered_at < pong_at, (page_now, answered_at, pong_at)


def test_escape_in_the_3d_view_is_estop(page: Page, app: App) -> None:
    with_3d_view(page)
    subject = app.create_subject(code())
    open_run(page, subject)
    viser_frame(page)
    sid = start_hold(page, app, subject)
    # Beside two CPU hogs the software-drawn view took over 10 s to take a click (a
    # fresh-clone run failed there): the click that puts the focus in it may take 30 s.
    # The Escape below must be pressed inside the 3D view, not on the page around it.
    page.locator("#viser-frame").click(position={"x": 60, "y": 200}, timeout=30_000)
    expect(page.locator("#viser-frame")).to_be_focused()
    from_listener = listener_answers(page)
    page.keyboard.press("Escape")
    expect(page.get_by_test_id("fault-banner")).to_contain_text(re.compile("e-stop", re.I))
    assert app.wait_idle(5.0)["state"] == "estopped"
    assert app.session(sid)["reason"] in ESTOP_REASONS
    expect(page.get_by_test_id("notice")).to_contain_text("accepted by the server")
    assert 202 in from_listener


def skin_pixels(shot: bytes) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Rows and columns of the leg's skin in a screenshot, and the image's height and width."""
    pixels = mpimg.imread(io.BytesIO(shot))[:, :, :3]
    # Skin, shaded: warm and light (red above green above blue), unlike the grid, the seat and the cuffs.
    r, g, b = pixels[..., 0], pixels[..., 1], pixels[..., 2]
    skin = (r > 0.55) & (r - g > 0.08) & (g - b > 0.05) & (r - b > 0.18)
    rows, cols = np.nonzero(skin)
    height, width = skin.shape
    return rows, cols, (height, width)


@pytest.mark.parametrize(("width", "height"), [(1024, 768), (1280, 800)])
def test_the_view_is_framed_on_the_leg_with_its_panel_folded(
    page: Page, app: App, screenshots: Path, width: int, height: int
) -> None:
    """At a tablet's 1024×768 and a laptop's 1280×800 (at 1024 the panel covered the leg)."""
    page.set_viewport_size({"width": width, "height": height})
    with_3d_view(page)
    open_run(page)
    frame = viser_frame(page)
    # viser's own panel (its status line) and its software-rendering notice are not over the scene.
    expect(frame.get_by_text("view only: sessions are run from the dashboard")).to_be_hidden()
    expect(frame.get_by_text("Software WebGL rendering detected")).to_be_hidden()
    # The scene arrives over the view's websocket and is drawn in software: on a busy
    # machine that takes seconds, so the test waits for the leg to be drawn.
    deadline = time.monotonic() + 30
    path = screenshots / f"23-3d-view-{width}x{height}.png"
    while True:
        shot = page.locator("#viser-frame").screenshot(path=str(path), timeout=30_000)
        rows, cols, (shot_h, shot_w) = skin_pixels(shot)
        if len(rows) > 300 or time.monotonic() > deadline:
            break
        page.wait_for_timeout(500)
    assert len(rows) > 300, "the leg is not in view"
    # The whole leg (thigh, shank, foot) inside the frame, not cut at an edge.
    assert rows.min() > 2 and rows.max() < shot_h - 3, (rows.min(), rows.max(), shot_h)
    assert cols.min() > 2 and cols.max() < shot_w - 3, (cols.min(), cols.max(), shot_w)
