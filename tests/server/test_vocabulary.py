"""One vocabulary: the page shows the server's words (``GET /api/vocabulary``) and defines none.

Before, the page restated them with other wordings: "E-STOP" and "Safety stop" for the
endings in the progress table, "left side" for a side the report called "left", the
exercise and law names in three files.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import httpx

from sessions.wording import vocabulary
from tests.support import REPO_ROOT

WEB = REPO_ROOT / "web"


def _words(tree: Any, key: str = "") -> Iterator[tuple[str, str]]:
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _words(v, k if isinstance(v, str) else key or k)
    else:
        yield key, tree


def _server_words() -> set[str]:
    """Every word the server defines that is not just its key written out ("idle" for idle)."""
    return {w for key, w in _words(vocabulary()) if w and w.lower() != key.lower()}


def _page_literals() -> dict[str, set[str]]:
    found: dict[str, set[str]] = {}
    for path in sorted(WEB.glob("*.js")):
        text = path.read_text()
        strings = re.findall(r'"((?:[^"\\\n]|\\.)*)"', text) + re.findall(r"'((?:[^'\\\n]|\\.)*)'", text)
        strings += re.findall(r"`((?:[^`\\]|\\.)*)`", text)
        found[path.name] = {s.strip() for s in strings}
    html = (WEB / "index.html").read_text()
    found["index.html"] = {t.strip() for t in re.findall(r">([^<>]+)<", html)}
    return found


def test_the_page_defines_no_word_the_server_defines() -> None:
    words = _server_words()
    assert {"Knee swing", "Ended by E-STOP", "left side", "APSMC (adaptive proxy)"} <= words
    restated = {name: sorted(literals & words) for name, literals in _page_literals().items() if literals & words}
    assert not restated, f"the page restates the server's words: {restated}"


def test_the_vocabulary_route_serves_the_servers_words(client: httpx.Client) -> None:
    r = client.get("/api/vocabulary")
    assert r.status_code == 200
    assert r.json() == vocabulary()
    assert r.json()["endings"]["estopped"] == {"title": "Ended by E-STOP", "short": "E-STOPPED"}
