"""Static assets compressed and cacheable.

The page's load time is a figure, measured by ``benchmarks/page_responsiveness.py``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest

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
