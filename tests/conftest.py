"""Fixtures shared by the test packages (each test folder may add its own conftest.py)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

from sessions import SessionStore

settings.register_profile("suite", deadline=None)
settings.load_profile("suite")
"""Property tests check behaviour, not time: on a busy machine one example may take longer than
hypothesis's 200 ms default deadline without anything being wrong."""


@pytest.fixture
def store(tmp_path: Path) -> Iterator[SessionStore]:
    """A real session store on a new SQLite file in a folder of its own."""
    with SessionStore(tmp_path / "db" / "orthosis.sqlite3") as opened:
        yield opened
