"""Opening the writer and reader connections.

Durability choice: ``journal_mode=WAL`` with ``synchronous=NORMAL``.

- WAL lets readers (the web server, the CLI) read while the recorder writes, and a
  commit is one sequential append to the ``-wal`` file.
- With ``synchronous=NORMAL`` SQLite does not fsync the WAL at each commit, only at
  checkpoints. A committed transaction is in the OS page cache the moment ``COMMIT``
  returns, so it survives a crash or ``SIGKILL`` of the process (the kernel still
  writes it out); the database is never corrupted either way. What NORMAL gives up is
  durability on power loss or a kernel panic: the last transactions since the previous
  checkpoint may be rolled back (the file stays consistent). For a recorder committing
  every 0.1 s at 1 kHz, an fsync per commit (``FULL``) would cost 10 fsyncs a second
  for protection against an event (power cut) in which the session is lost anyway; the
  process-crash case, which is the one that matters here, is covered.

New files also get ``auto_vacuum=INCREMENTAL`` (so deleting a session can hand its
pages back to the filesystem) and the writer runs with ``secure_delete=ON`` (deleted
clinical data is overwritten, not just unlinked from the b-tree).

Readers open the file with a ``mode=ro`` URI and ``query_only=ON``: they cannot write
even by mistake, and they never run migrations.
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

from sessions.errors import NotFoundError, StoreError

BUSY_TIMEOUT_S = 10.0
"""How long a connection waits for a lock held by another connection."""

JOURNAL_SIZE_LIMIT_BYTES = 32 * 1024 * 1024
"""The ``-wal`` file is truncated back to this size after a checkpoint."""


def _uri(path: Path, mode: str) -> str:
    return f"{path.resolve().as_uri()}?mode={mode}"


def connect_writer(path: str | os.PathLike[str], *, create: bool = True) -> sqlite3.Connection:
    """Open the writer connection (autocommit mode; transactions are explicit).

    Args:
        path: Database file. Its parent folders are created when ``create`` is true.
        create: Create the file if missing; when false a missing file raises.

    Raises:
        NotFoundError: ``create`` is false and the file does not exist.
        StoreError: The file cannot be switched to WAL mode.
    """
    db = Path(path).expanduser()
    if create:
        db.parent.mkdir(parents=True, exist_ok=True)
    elif not db.exists():
        raise NotFoundError("database", str(db))
    conn = sqlite3.connect(
        _uri(db, "rwc" if create else "rw"),
        uri=True,
        isolation_level=None,
        check_same_thread=False,
        timeout=BUSY_TIMEOUT_S,
    )
    try:
        if conn.execute("PRAGMA page_count").fetchone()[0] == 0:
            conn.execute("PRAGMA auto_vacuum = INCREMENTAL")
        mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        if str(mode).lower() != "wal":
            raise StoreError(f"{db}: cannot use WAL journal mode (got {mode!r})")
        conn.execute("PRAGMA synchronous = NORMAL")
        conn.execute("PRAGMA foreign_keys = ON")
        conn.execute("PRAGMA secure_delete = ON")
        conn.execute(f"PRAGMA journal_size_limit = {JOURNAL_SIZE_LIMIT_BYTES}")
    except BaseException:
        conn.close()
        raise
    return conn


def connect_reader(path: str | os.PathLike[str]) -> sqlite3.Connection:
    """Open a read-only connection.

    Raises:
        NotFoundError: The file does not exist.
    """
    db = Path(path).expanduser()
    if not db.exists():
        raise NotFoundError("database", str(db))
    conn = sqlite3.connect(
        _uri(db, "ro"),
        uri=True,
        isolation_level=None,
        check_same_thread=False,
        timeout=BUSY_TIMEOUT_S,
    )
    conn.execute("PRAGMA query_only = ON")
    return conn
