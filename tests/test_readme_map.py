"""The README's "What is where" table matches the tree: what it names exists, and no package is left out."""

from __future__ import annotations

import re

from tests.support import REPO_ROOT

NAMED = re.compile(r"`([\w./-]+(?:\.py|/))`")


def _rows() -> dict[str, str]:
    text = (REPO_ROOT / "README.md").read_text()
    table = text.split("## What is where", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 2 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = cells[1]
    return rows


def test_every_file_and_folder_the_table_names_exists() -> None:
    missing = []
    for folder, what in _rows().items():
        base = REPO_ROOT / folder
        assert base.is_dir(), f"the table names a folder {folder} that does not exist"
        for name in NAMED.findall(what):
            if name.startswith(("tests/", "docs/", "server/web/")) or "…" in name:
                continue
            target = name.rstrip("/").split("/")[-1]
            if not any(p.name == target for p in base.rglob(target)) and not (REPO_ROOT / name).exists():
                missing.append(f"{folder}: {name}")
    assert missing == []


def test_every_package_folder_is_in_the_table() -> None:
    rows = _rows()
    left_out = []
    for init in sorted(REPO_ROOT.glob("*/*/__init__.py")):
        folder = init.parent
        top = f"{folder.parent.name}/"
        own = f"{folder.relative_to(REPO_ROOT)}/"
        if folder.parent.name in ("tests", ".venv") or top not in rows or own in rows:
            continue
        if f"`{folder.name}/`" not in rows[top]:
            left_out.append(own)
    assert left_out == [], f"package folders the README's table does not name: {left_out}"


def test_the_table_checks_something() -> None:
    rows = _rows()
    assert {"control_core/", "sessions/", "server/", "orthosis/", "sweeps/"} <= set(rows)
    assert sum(len(NAMED.findall(what)) for what in rows.values()) > 50
