"""One live owner per database: an exclusive lock held for the owner's lifetime, and a heartbeat.

A server records into its database and, when it starts, marks sessions left ``running``
by a dead process as aborted. A second server on the same file must not do either while
the first one lives. So the owner holds an exclusive ``flock`` on ``<db>.owner`` from
start to exit; the kernel releases it when the process dies, however it dies, so a lock
that can be taken means the previous owner is gone. The file also holds who the owner
is (pid, host, port, start time) and a heartbeat refreshed every few seconds, so a
refused second server can name the owner and say whether it still looks alive.

``flock`` is advisory and local: it holds between processes of one machine on a local
file system (the device's own disk), which is what a device database is.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from sessions.errors import StoreError

HEARTBEAT_S = 2.0
"""Interval of the owner's heartbeat."""

_RECORD_BYTES = 1024


class DatabaseOwnedError(StoreError):
    """The database has a live owner (another server)."""

    def __init__(self, path: Path, owner: OwnerInfo | None) -> None:
        self.path = path
        self.owner = owner
        who = owner.describe() if owner is not None else "another process"
        super().__init__(f"the database {path} is in use by {who}")


@dataclass(frozen=True, slots=True)
class OwnerInfo:
    """Who owns a database."""

    pid: int
    host: str
    port: int | None
    started_at: float
    heartbeat_at: float

    def describe(self, now: float | None = None) -> str:
        """The owner in words: ``orthosis serve (pid 123 on host, port 8000), heartbeat 1 s ago``."""
        age = (time.time() if now is None else now) - self.heartbeat_at
        port = f", port {self.port}" if self.port else ""
        return f"orthosis serve (pid {self.pid} on {self.host}{port}), last heartbeat {age:.0f} s ago"


def owner_path(db_path: Path) -> Path:
    """The owner file of a database."""
    return db_path.with_name(db_path.name + ".owner")


def read_owner(db_path: Path) -> OwnerInfo | None:
    """Who the owner file says owns ``db_path`` (None when nobody wrote it or it is unreadable)."""
    try:
        text = owner_path(db_path).read_bytes().rstrip(b"\0 \n").decode("utf-8")
        data: dict[str, Any] = json.loads(text)
        return OwnerInfo(**data)
    except (OSError, ValueError, TypeError):
        return None


class DatabaseOwner:
    """Holds ``db_path`` for this process: :meth:`acquire` once, :meth:`release` at exit.

    Args:
        db_path: The database file.
        port: The port the owner serves on (shown to a refused second server).

    Concurrency: :meth:`acquire` and :meth:`release` from one thread; the heartbeat runs
    in a thread of its own.
    """

    def __init__(self, db_path: Path, *, port: int | None = None) -> None:
        self.path = Path(db_path)
        self.port = port
        self._fd: int | None = None
        self._info: OwnerInfo | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def held(self) -> bool:
        """True while this process owns the database."""
        return self._fd is not None

    def acquire(self) -> None:
        """Take the lock and start the heartbeat.

        Raises:
            DatabaseOwnedError: A live process owns the database.
            StoreError: The owner file cannot be opened.
        """
        target = owner_path(self.path)
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(target, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise StoreError(f"cannot open the owner file {target}: {exc}") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise DatabaseOwnedError(self.path, read_owner(self.path)) from None
        now = time.time()
        self._fd = fd
        self._info = OwnerInfo(os.getpid(), socket.gethostname(), self.port, now, now)
        self._write()
        self._stop.clear()
        self._thread = threading.Thread(target=self._beat, name="db-owner-heartbeat", daemon=True)
        self._thread.start()

    def release(self) -> None:
        """Stop the heartbeat and let the database go (safe to call twice)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        fd, self._fd = self._fd, None
        if fd is None:
            return
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
        with contextlib.suppress(OSError):
            fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)

    def _write(self) -> None:
        fd, info = self._fd, self._info
        if fd is None or info is None:
            return
        record = json.dumps(asdict(info)).encode("utf-8").ljust(_RECORD_BYTES)
        # One write of a fixed-size record at the start: a reader never sees half of it.
        os.pwrite(fd, record, 0)

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            if self._info is not None:
                self._info = OwnerInfo(**{**asdict(self._info), "heartbeat_at": time.time()})
            with contextlib.suppress(OSError):
                self._write()

    def __enter__(self) -> DatabaseOwner:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
