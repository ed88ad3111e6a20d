"""Database files the server cannot record into are refused in one line that says what to do,
and nothing is written beside them.

The immutable file and the read-only file system are real (``chattr +i``, a tmpfs mounted
read-only): the suite runs as root, as CI does (it installs Debian packages).
"""

from __future__ import annotations

import sqlite3
import subprocess
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from sessions.store import SessionStore
from tests.support.servers import run_server_expecting_refusal, start_server, stop


def files_beside(db: Path) -> list[str]:
    return sorted(p.name for p in db.parent.iterdir())


def test_a_migration_row_newer_than_the_software_is_refused(tmp_path: Path) -> None:
    db = tmp_path / "orthosis.sqlite3"
    SessionStore(db).close()
    conn = sqlite3.connect(db)
    with conn:
        conn.execute("INSERT INTO schema_migrations VALUES (99, 'from the future', '2030-01-01T00:00:00+00:00')")
    conn.close()  # the last connection: the write is checkpointed into the file
    before = db.read_bytes()
    refused = run_server_expecting_refusal(db)
    assert refused.returncode == 2, refused.stderr
    assert "newer than this software" in refused.stderr and "99" in refused.stderr
    assert "Traceback" not in refused.stderr and len(refused.stderr.strip().splitlines()) == 1
    assert db.read_bytes() == before


@pytest.fixture
def immutable_db(tmp_path: Path) -> Iterator[Path]:
    db = tmp_path / "orthosis.sqlite3"
    with SessionStore(db) as store:
        store.create_subject("IMM01", body_mass_kg=70, height_m=1.75)
    for leftover in tmp_path.glob("orthosis.sqlite3?*"):
        leftover.unlink()  # the -reserve file: what a copy from elsewhere would not have
    subprocess.run(["chattr", "+i", str(db)], check=True)
    try:
        yield db
    finally:
        subprocess.run(["chattr", "-i", str(db)], check=True)


def test_an_immutable_file_is_refused_in_one_line_and_shown_read_only(immutable_db: Path) -> None:
    before = files_beside(immutable_db)
    refused = run_server_expecting_refusal(immutable_db)
    assert refused.returncode == 2, refused.stderr
    assert "Traceback" not in refused.stderr and len(refused.stderr.strip().splitlines()) == 1
    assert "cannot be written" in refused.stderr and "--read-only" in refused.stderr
    assert files_beside(immutable_db) == before


@pytest.fixture
def read_only_fs(tmp_path: Path) -> Iterator[Path]:
    source = tmp_path / "source"
    with SessionStore(source / "orthosis.sqlite3") as store:
        store.create_subject("RO01", body_mass_kg=70, height_m=1.75)
    mount = tmp_path / "ro"
    mount.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mount)], check=True)
    try:
        (mount / "orthosis.sqlite3").write_bytes((source / "orthosis.sqlite3").read_bytes())
        subprocess.run(["mount", "-o", "remount,ro", str(mount)], check=True)
        yield mount / "orthosis.sqlite3"
    finally:
        subprocess.run(["umount", str(mount)], check=True)


def test_a_read_only_file_system_is_refused_with_the_option_that_works(read_only_fs: Path) -> None:
    refused = run_server_expecting_refusal(read_only_fs)
    assert refused.returncode == 2, refused.stderr
    assert "Traceback" not in refused.stderr and len(refused.stderr.strip().splitlines()) == 1
    assert "read-only file system" in refused.stderr and "--read-only" in refused.stderr
    proc, url = start_server(read_only_fs, "--read-only")
    try:
        subjects = httpx.get(f"{url}/api/subjects", timeout=10).json()
        assert [s["code"] for s in subjects] == ["RO01"]
    finally:
        stop(proc)
