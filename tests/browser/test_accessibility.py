"""axe-core on every page: no critical or serious violation.

``tests/browser/vendor/axe.min.js`` is axe-core 4.14.1 (Deque Systems, MPL-2.0; its
licence beside it), from npm's package ``axe-core-4.14.1.tgz`` (sha256
e6b0ce02b84d892e2e33e403485e7f3d6c29e2be6df65daf44d89ba564139745), injected as it is.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Page

from tests.browser.helpers import code, every_page, without_3d_view

if TYPE_CHECKING:
    from tests.browser.conftest import App

pytestmark = pytest.mark.browser

AXE = Path(__file__).parent / "vendor" / "axe.min.js"

SERIOUS = """async () => {
  const result = await axe.run(document, { resultTypes: ["violations"] });
  return result.violations
    .filter((v) => v.impact === "critical" || v.impact === "serious")
    .map((v) => `${v.id} (${v.impact}): ${v.nodes.slice(0, 3).map((n) => n.target.join(" ")).join(" | ")}`);
}"""


def test_no_page_has_a_critical_or_serious_violation(page: Page, app: App) -> None:
    without_3d_view(page)
    subject = app.create_subject(code())
    done = app.run_session(subject["id"], duration_s=1.0)
    found = {}
    for route in every_page(subject["id"], done["id"]):
        page.goto(f"/{route}")
        page.wait_for_selector("html[data-ready]")
        page.wait_for_timeout(500)  # the view's data drawn
        page.add_script_tag(path=str(AXE))
        violations = page.evaluate(SERIOUS)
        if violations:
            found[route] = violations
    assert found == {}, found
