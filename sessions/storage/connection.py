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
import struct
from pathlib import Path

from sessions.errors import NotFoundError, NotWritableError, StoreError

BUSY_TIMEOUT_S = 10.0
"""How long a connection waits for a lock held by another connection."""

JOURNAL_SIZE_LIMIT_BYTES = 32 * 1024 * 1024
"""The ``-wal`` file is truncated back to this size after a checkpoint."""


def _uri(path: Path, mode: str) -> str:
    return f"{path.resolve().as_uri()}?mode={mode}"


_FS_IOC_GETFLAGS = 0x80086601
_FS_IMMUTABLE_FL = 0x10


def _immutable(path: Path) -> bool:
    """True when the file has the immutable attribute (``chattr +i``; Linux, best effort)."""
    try:
        import fcntl

        fd = os.open(path, os.O_RDONLY)
        try:
            flags = struct.unpack("i", fcntl.ioctl(fd, _FS_IOC_GETFLAGS, b"\0\0\0\0"))[0]
        finally:
            os.close(fd)
    except (OSError, ImportError):
        return False
    return bool(flags & _FS_IMMUTABLE_FL)


def check_writable(path: str | os.PathLike[str]) -> None:
    """Refuse, before anything is written, a database this process could only read.

    SQLite opens a file it may not write read-only without a word, and fails at the first
    write ("attempt to write a readonly database"); this says why up front: a read-only
    file system, an immutable file, a file or a folder (where SQLite keeps its ``-wal``
    and ``-shm`` files) without write permission.

    Raises:
        NotWritableError: Which of those it is.
    """
    db = Path(path).expanduser()
    folder = db.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if os.statvfs(folder).f_flag & os.ST_RDONLY:
        raise NotWritableError(f"{db} is on a read-only file system")
    if db.exists() and not os.access(db, os.W_OK):
        why = "the file is immutable (chattr +i)" if _immutable(db) else "its permissions forbid writing"
        raise NotWritableError(f"{db} cannot be written: {why}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise NotWritableError(f"{db} cannot be written: its folder {folder} cannot (SQLite keeps its journal there)")


def connect_writer(path: str | os.PathLike[str], *, create: bool = True) -> sqlite3.Connection:
    """Open the writer connection (autocommit mode; transactions are explicit).

    Args:
        path: Database file. Its parent folders are created when ``create`` is true.
        create: Create the file if missing; when false a missing file raises.

    Raises:
        NotFoundError: ``create`` is false and the file does not exist.
        NotWritableError: This process could only read it (:func:`check_writable`).
        StoreError: The file cannot be switched to WAL mode.
    """
    db = Path(path).expanduser()
    check_writable(db)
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

    On a read-only file system the file is opened ``immutable``: SQLite could not create
    the ``-shm`` file a WAL database needs, and nothing can change the file there.

    Raises:
        NotFoundError: The file does not exist.
    """
    db = Path(path).expanduser()
    if not db.exists():
        raise NotFoundError("database", str(db))
    on_read_only_fs = bool(os.statvfs(db.parent).f_flag & os.ST_RDONLY)
    conn = sqlite3.connect(
        _uri(db, "ro") + ("&immutable=1" if on_read_only_fs else ""),
        uri=True,
        isolation_level=None,
        check_same_thread=False,
        timeout=BUSY_TIMEOUT_S,
    )
    conn.execute("PRAGMA query_only = ON")
    return conn
