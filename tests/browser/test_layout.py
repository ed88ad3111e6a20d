"""The layout at a tablet's 1024x768 and a laptop's 1280x800: nothing overlaps, the state is always visible.

Measured by bounding boxes in chromium, with the longest words the bar can show (the
leg being brought to rest after a stop).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page, expect

from tests.browser.helpers import code, every_page, open_run, wait_running, without_3d_view
from tests.support.runtime import STALL_TOLERANT_SAFETY

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser

SIZES = [(1024, 768), (1280, 800)]

BAR_OVERLAPS = """() => {
  const boxes = [...document.querySelectorAll(
    '#safety-bar .title, #safety-bar nav a, #safety-bar .bar-status > :not([hidden]), #safety-bar .bar-buttons button'
  )].map((el) => [el.id || el.textContent.trim().slice(0, 24), el.getBoundingClientRect()]);
  const bad = [];
  for (let i = 0; i < boxes.length; i++) for (let j = i + 1; j < boxes.length; j++) {
    const [a, ra] = boxes[i], [b, rb] = boxes[j];
    const x = Math.min(ra.right, rb.right) - Math.max(ra.left, rb.left);
    const y = Math.min(ra.bottom, rb.bottom) - Math.max(ra.top, rb.top);
    if (x > 0.5 && y > 0.5) bad.push(`${a} / ${b}`);
  }
  const tall = (el) => el.getBoundingClientRect().height > 2 * parseFloat(getComputedStyle(el).lineHeight || 20);
  const lines = [...document.querySelectorAll('#safety-bar nav a, #bar-state')]
    .filter((el) => el.getClientRects().length > 1 || tall(el))
    .map((el) => `${el.textContent.trim()} wraps`);
  const bar = document.getElementById('safety-bar').getBoundingClientRect();
  return { bad: [...bad, ...lines], barHeight: bar.height, width: document.documentElement.scrollWidth };
}"""


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_the_safety_bar_holds_one_row_without_overlap_while_the_leg_is_brought_to_rest(
    page: Page, app: App, width: int, height: int, screenshots: Path
) -> None:
    without_3d_view(page)
    page.set_viewport_size({"width": width, "height": height})
    subject = app.create_subject(code())
    open_run(page, subject)
    idle = page.evaluate(BAR_OVERLAPS)
    assert idle["bad"] == [], idle
    trajectory = {"kind": "sine", "duration_s": 20}
    body = {"subject_id": subject["id"], "trajectory": trajectory, "safety": STALL_TOLERANT_SAFETY}
    r = app.http.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    sid = wait_running(page)
    assert app.http.post(f"/api/sessions/{sid}/stop").status_code == 202
    expect(page.get_by_test_id("bar-state")).to_contain_text("bringing the leg to rest", timeout=5_000)
    resting = page.evaluate(BAR_OVERLAPS)
    page.screenshot(path=str(screenshots / f"layout-{width}x{height}-bringing-to-rest.png"))
    assert resting["bad"] == [], resting
    assert resting["barHeight"] <= idle["barHeight"] + 1, (idle, resting)
    assert resting["width"] <= width, resting  # no sideways scrolling
    expect(page.get_by_test_id("bar-state")).to_be_in_viewport(ratio=1.0)
    app.wait_idle()


SPILLS = """() => {
  const visible = (el) => el.getClientRects().length > 0 && getComputedStyle(el).visibility !== 'hidden';
  const scrolls = (el) => ['auto', 'scroll'].includes(getComputedStyle(el).overflowX);
  const name = (el) => el.id || el.dataset.testid || el.tagName.toLowerCase() + '.' + el.className;
  const bad = [];
  const cards = [...document.querySelectorAll('main .card')].filter(visible);
  for (const card of cards) {
    const box = card.getBoundingClientRect();
    for (const el of card.querySelectorAll('*')) {
      if (!visible(el)) continue;
      // A fixed overlay (the patient view) is placed on the page, not in its card.
      const fixed = (e) => e && getComputedStyle(e).position === 'fixed';
      if (fixed(el) || fixed(el.closest('.bio'))) continue;
      // A table in its scrolling wrapper may be wider than the card: it scrolls inside it.
      let inner = el.parentElement, scrolled = false;
      while (inner && inner !== card) { if (scrolls(inner)) { scrolled = true; break; } inner = inner.parentElement; }
      if (scrolled) continue;
      const r = el.getBoundingClientRect();
      if (r.width && (r.right > box.right + 1 || r.left < box.left - 1)) {
        const by = Math.max(r.right - box.right, box.left - r.left).toFixed(0);
        bad.push(`${name(el)} spills out of ${name(card)} by ${by} px`);
      }
    }
  }
  for (let i = 0; i < cards.length; i++) for (let j = i + 1; j < cards.length; j++) {
    if (cards[i].contains(cards[j]) || cards[j].contains(cards[i])) continue;
    const a = cards[i].getBoundingClientRect(), b = cards[j].getBoundingClientRect();
    const x = Math.min(a.right, b.right) - Math.max(a.left, b.left);
    const y = Math.min(a.bottom, b.bottom) - Math.max(a.top, b.top);
    if (x > 0.5 && y > 0.5) bad.push(`${name(cards[i])} overlaps ${name(cards[j])}`);
  }
  return { bad: bad.slice(0, 12), width: document.documentElement.scrollWidth };
}"""


OVER_THE_VIEW = """() => {
  const view = document.querySelector('.bio').getBoundingClientRect();
  const bad = [];
  for (const fx of [0.05, 0.3, 0.5, 0.7, 0.95]) for (const fy of [0.05, 0.3, 0.5, 0.7, 0.95]) {
    const x = view.left + fx * view.width, y = view.top + fy * view.height;
    const top = document.elementFromPoint(x, y);
    if (!top || !top.closest('.bio, #btn-patient-view, #banners')) {
      const what = top ? top.outerHTML.slice(0, 60) : 'nothing';
      bad.push(`${x.toFixed(0)},${y.toFixed(0)}: ${what} over the patient view`);
    }
  }
  return bad.slice(0, 6);
}"""


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_every_page_fits_without_spilling_or_overlap(
    page: Page, app: App, width: int, height: int, screenshots: Path
) -> None:
    """Each page at both sizes, with a patient and a recorded session: nothing spills out of its
    card, no card overlaps another, no sideways scrolling, the state in view; a screenshot each."""
    without_3d_view(page)
    page.set_viewport_size({"width": width, "height": height})
    subject = app.create_subject(code())
    done = app.run_session(subject["id"], duration_s=1.0)
    open_run(page, subject)  # the patient chosen: its preview drawn on the Run page
    # Its last session in words (it read "(#1, completed)").
    expect(page.get_by_test_id("patient-summary")).to_contain_text(f"(#{done['id']}, Completed)")
    found = {}
    for route in every_page(subject["id"], done["id"]):
        page.goto(f"/{route}")
        page.wait_for_selector("html[data-ready]")
        page.wait_for_timeout(700)  # the view's data and plots drawn
        layout = page.evaluate(SPILLS)
        bar = page.evaluate(BAR_OVERLAPS)
        name = route.strip("#/").split("/")[0]
        page.screenshot(path=str(screenshots / f"page-{name}-{width}x{height}.png"), full_page=True)
        problems = layout["bad"] + bar["bad"]
        if layout["width"] > width:
            problems.append(f"scrolls sideways: {layout['width']} px")
        if not page.get_by_test_id("bar-state").is_visible():
            problems.append("the state is not shown")
        if problems:
            found[route] = problems
    # The Run page's patient view (the preview plot was drawn over it).
    page.goto("/#/run")
    page.wait_for_selector("html[data-ready]")
    page.get_by_test_id("patient-view").click()
    expect(page.locator("body")).to_have_class(re.compile("patient-view"))
    page.wait_for_timeout(500)
    layout = page.evaluate(SPILLS)
    page.screenshot(path=str(screenshots / f"page-patient-view-{width}x{height}.png"))
    covered = page.evaluate(OVER_THE_VIEW)
    if layout["bad"] or layout["width"] > width or covered:
        found["#/run (patient view)"] = [*layout["bad"], *covered, f"width {layout['width']} px"]
    assert found == {}, found
