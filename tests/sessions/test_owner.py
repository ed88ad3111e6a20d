"""One live owner per database: a second owner is refused while the first lives, and only then."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from sessions.owner import HEARTBEAT_S, DatabaseOwnedError, DatabaseOwner, read_owner
from tests.support import REPO_ROOT

HOLDER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from sessions.owner import DatabaseOwner
    owner = DatabaseOwner(Path(sys.argv[1]), port=8123)
    owner.acquire()
    print("held", flush=True)
    time.sleep(120)
    """
)


def hold_in_a_child(db: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(db)], cwd=REPO_ROOT, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_owner_is_refused_and_told_who_owns_it(tmp_path: Path) -> None:
    db = tmp_path / "orthosis.sqlite3"
    proc = hold_in_a_child(db)
    try:
        with pytest.raises(DatabaseOwnedError) as err:
            DatabaseOwner(db).acquire()
        owner = err.value.owner
        assert owner is not None and owner.pid == proc.pid and owner.port == 8123
        assert f"pid {proc.pid}" in str(err.value) and "port 8123" in str(err.value)
    finally:
        proc.kill()
        proc.wait()


def test_a_dead_owner_lets_the_database_go(tmp_path: Path) -> None:
    db = tmp_path / "orthosis.sqlite3"
    proc = hold_in_a_child(db)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with DatabaseOwner(db, port=9000) as owner:
        assert owner.held
        info = read_owner(db)
        assert info is not None and info.pid == os.getpid() and info.port == 9000
    assert not owner.held


def test_the_heartbeat_moves(tmp_path: Path) -> None:
    db = tmp_path / "orthosis.sqlite3"
    with DatabaseOwner(db):
        first = read_owner(db)
        assert first is not None
        deadline = time.monotonic() + 4 * HEARTBEAT_S
        while (now := read_owner(db)) is not None and now.heartbeat_at == first.heartbeat_at:
            assert time.monotonic() < deadline, "no heartbeat"
            time.sleep(0.1)
        assert now is not None and now.started_at == first.started_at


def test_release_then_acquire_again_in_one_process(tmp_path: Path) -> None:
    db = tmp_path / "orthosis.sqlite3"
    owner = DatabaseOwner(db)
    owner.acquire()
    with pytest.raises(DatabaseOwnedError):
        DatabaseOwner(db).acquire()  # flock: a second open file is a second owner, even here
    owner.release()
    owner.release()
    with DatabaseOwner(db) as again:
        assert again.held
