"""The suite's own arrangement: the files it starts first are still there."""

from __future__ import annotations

from tests.conftest import LONG_FILES
from tests.support import REPO_ROOT


def test_every_long_file_named_first_exists() -> None:
    missing = [name for name in LONG_FILES if not (REPO_ROOT / name).is_file()]
    assert not missing, f"tests/conftest.py LONG_FILES names files that are gone: {missing}"
