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

LONG_FILES = (
    "tests/server/test_fuzz.py",
    "tests/server/test_clinic.py",
    "tests/control_core/runtime/test_process_runner.py",
    "tests/sessions/clinic/test_faults.py",
    "tests/server/test_ownership.py",
    "tests/server/test_lifecycle.py",
    "tests/server/jobs/test_pendulum_api.py",
    "tests/sweeps/test_dask.py",
    "tests/server/test_api.py",
    "tests/server/test_clinical_records.py",
    "tests/server/test_wheel.py",
)
"""Files that took over 20 s each (quiet, 3 workers), collected first: pytest-xdist hands
files out in collection order, and the fuzz (over a minute), last in the alphabet, used to
end the run alone on one worker while the others had nothing left."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The long files first, in the order of :data:`LONG_FILES`; the rest keep theirs."""
    rank = {name: i for i, name in enumerate(LONG_FILES)}
    root = Path(__file__).resolve().parent.parent

    def key(item: pytest.Item) -> int:
        return rank.get(item.path.resolve().relative_to(root).as_posix(), len(rank))

    items.sort(key=key)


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
