"""Fixtures shared by the test packages (each test folder may add its own conftest.py)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

from sessions import SessionStore
from testbed.postgres import PgCluster, find_bin_dir, running_cluster

settings.register_profile("suite", deadline=None)
settings.load_profile("suite")
"""Property tests check behaviour, not time: on a busy machine one example may take longer than
hypothesis's 200 ms default deadline without anything being wrong."""


@pytest.fixture
def store(tmp_path: Path) -> Iterator[SessionStore]:
    """A real session store on a new SQLite file in a folder of its own."""
    with SessionStore(tmp_path / "db" / "orthosis.sqlite3") as opened:
        yield opened


@pytest.fixture(scope="session")
def pg_cluster() -> Iterator[PgCluster]:
    """A real PostgreSQL server of the tests' own (Debian's binaries), for the whole run.

    Skipped, saying why, only outside CI when the binaries are missing
    (``bash .ci/install-system-packages.sh`` installs them); in CI it fails instead.
    """
    if find_bin_dir() is None:
        reason = "PostgreSQL binaries not found (apt-get install postgresql, or set ORTHOSIS_PG_BIN)"
        if os.environ.get("CI"):
            pytest.fail(reason)
        pytest.skip(reason)
    with running_cluster() as cluster:
        yield cluster


@pytest.fixture
def clinic_url(pg_cluster: PgCluster) -> str:
    """The URL (with its password) of a new, empty clinic database on the test server."""
    return pg_cluster.url(pg_cluster.new_database())
