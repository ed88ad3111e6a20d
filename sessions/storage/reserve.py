"""Space kept back on the database's disk for the writes that close a session.

When the disk fills during a session, the recorder's sample writes fail and the loop
is stopped; what must still be written is small (the recorder's error event, the END
event, the final status and reason). Without room for it the row stayed ``running``
and the cause was lost. :class:`SpaceReserve` keeps a file of
:data:`RESERVE_BYTES` (allocated, not sparse) next to the database; a write that fails
with SQLITE_FULL frees it and is tried once more (:meth:`Database.write_final`), and
the freed space takes those last writes. While the reserve cannot be made again (the
disk is still full), :meth:`Database.write_problem` says so and new sessions are
refused.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
from pathlib import Path

log = logging.getLogger(__name__)

RESERVE_BYTES = 1024 * 1024
"""Size of the reserve file (the closing writes take a few pages of 4 KiB)."""

MIN_FREE_BYTES = 16 * 1024 * 1024
"""Free space a new session needs besides the reserve (about ten minutes at 1 kHz)."""


class SpaceReserve:
    """The reserve file of one database.

    Args:
        db_path: The database file; the reserve is ``<name>-reserve`` beside it.
        size_bytes: Size of the reserve.

    Concurrency: call from one thread at a time (the database's lock).
    """

    def __init__(self, db_path: Path, size_bytes: int = RESERVE_BYTES) -> None:
        self.path = db_path.with_name(db_path.name + "-reserve")
        self.size_bytes = size_bytes

    @property
    def held(self) -> bool:
        """True while the reserve file exists at its full size."""
        try:
            return self.path.stat().st_size >= self.size_bytes
        except OSError:
            return False

    def ensure(self) -> bool:
        """Make the reserve when it is missing; False when the disk has no room for it."""
        if self.held:
            return True
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT, 0o600)
            try:
                os.posix_fallocate(fd, 0, self.size_bytes)
            finally:
                os.close(fd)
        except OSError as exc:
            with contextlib.suppress(OSError):
                self.path.unlink()
            log.warning("no room for the database's reserve %s: %s", self.path, exc)
            return False
        return True

    def release(self) -> bool:
        """Free the reserve; True when there was one to free."""
        try:
            self.path.unlink()
        except FileNotFoundError:
            return False
        log.warning("database disk full: reserve %s freed for the closing writes", self.path)
        return True

    def problem(self, min_free_bytes: int = MIN_FREE_BYTES) -> str | None:
        """Why a new session cannot be recorded now (None when it can)."""
        if not self.ensure():
            return "the database's disk is full (no room even for the closing writes of a session)"
        free = shutil.disk_usage(self.path.parent).free
        if free < min_free_bytes:
            return f"the database's disk has {free // 1024} KiB free; a session needs {min_free_bytes // 1024} KiB"
        return None
