"""The one writer connection of a database file, and its transactions.

Concurrency: a :class:`Database` is thread-safe. It owns the process's single writer
connection and serialises every write transaction under a lock (the recorder thread's
batch commits, the server's subject edits). Write transactions are short (a batch of
chunks takes a few milliseconds), so nobody waits long. Reads go through
:class:`~sessions.reader.SessionReader` connections opened read-only: one shared
reader (:attr:`Database.queries`) and private ones from :meth:`Database.reader`.
"""

from __future__ import annotations

import os
import re
import sqlite3
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from datetime import datetime
from pathlib import Path
from types import TracebackType
from typing import Any, Self, TypeVar

from sessions.errors import InvalidValueError, StoreError
from sessions.reader import SessionReader
from sessions.storage.clinic_schema import device_id_of
from sessions.storage.connection import connect_writer
from sessions.storage.migrations import migrate
from sessions.storage.reserve import SpaceReserve
from sessions.storage.values import utc_now

T = TypeVar("T")
_SQLITE_FULL = 13


def _is_full(exc: sqlite3.OperationalError) -> bool:
    code = getattr(exc, "sqlite_errorcode", None)
    return (code is not None and int(code) & 0xFF == _SQLITE_FULL) or "disk is full" in str(exc)


_PRAGMA_NAME = re.compile(r"^[a-z_]+$")
_PRAGMA_VALUE = re.compile(r"^[A-Za-z0-9_-]+$")


class Database:
    """The writer connection: open and migrate, transactions, readers, close.

    Args:
        path: Database file; created (with its folders) on first use unless ``create``
            is false. Pending migrations are applied on open.
        create: Create a missing file. When false, a missing file raises
            :class:`NotFoundError`.
        clock: This device's clock (UTC), read for the times of edits of shared
            records (the uploader measures its offset from the clinic's).

    Raises:
        SchemaError: The file was written by newer software.
    """

    def __init__(
        self, path: str | os.PathLike[str], *, create: bool = True, clock: Callable[[], datetime] = utc_now
    ) -> None:
        self.path = Path(path).expanduser()
        self.clock = clock
        self._lock = threading.RLock()
        self._conn = connect_writer(self.path, create=create)
        try:
            self.migrations_applied = migrate(self._conn)
            self.device_id = device_id_of(self._conn)
            """This database's device id (made once, kept for its lifetime)."""
        except BaseException:
            self._conn.close()
            raise
        self._shared_reader: SessionReader | None = None
        self._recording: set[int] = set()
        self._closed = False
        self.reserve = SpaceReserve(self.path)
        """Space freed for the writes that close a session when the disk is full."""
        self.reserve.ensure()

    # -- lifecycle -------------------------------------------------------------------

    def close(self) -> None:
        """Close the writer and the shared reader (safe to call twice).

        Stop the recorders first (their END event, or ``request_stop()`` and
        ``join()``): a recorder writing after the close fails like on a broken disk.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self._shared_reader is not None:
                self._shared_reader.close()
            self._conn.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def reader(self) -> SessionReader:
        """A new private read-only connection (the caller closes it)."""
        return SessionReader(self.path)

    @property
    def queries(self) -> SessionReader:
        """The store's shared reader (thread-safe, calls are serialised)."""
        reader = self._shared_reader
        if reader is None:
            with self._lock:  # taken only once: never wait behind a batch commit after
                if self._shared_reader is None:
                    self._shared_reader = SessionReader(self.path)
                reader = self._shared_reader
        return reader

    def pragma(self, name: str, value: int | str | None = None) -> list[tuple[Any, ...]]:
        """Run ``PRAGMA name [= value]`` on the writer connection.

        For diagnostics and tests (``query_only``, ``max_page_count`` make writes fail
        for real). Names and values are checked against a strict pattern because a
        PRAGMA cannot take SQL parameters.
        """
        if not _PRAGMA_NAME.match(name):
            raise InvalidValueError(f"bad pragma name {name!r}")
        sql = f"PRAGMA {name}"
        if value is not None:
            text = str(int(value)) if isinstance(value, (bool, int)) else str(value)
            if not _PRAGMA_VALUE.match(text):
                raise InvalidValueError(f"bad pragma value {value!r}")
            sql += f" = {text}"
        with self._lock:
            return list(self._conn.execute(sql).fetchall())

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            if self._closed:
                raise StoreError("the session store is closed")
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                yield self._conn
                self._conn.execute("COMMIT")
            except BaseException:
                if self._conn.in_transaction:
                    with suppress(sqlite3.Error):
                        self._conn.execute("ROLLBACK")
                raise

    def write_final(self, write: Callable[[], T]) -> T:
        """Run ``write`` (one store write); on a full disk free the reserve and try once more.

        For the writes that close a session (its error and END events, its final status):
        they must land even when the disk filled during the session.

        Raises:
            sqlite3.OperationalError: The write failed again (or for another reason).
        """
        try:
            return write()
        except sqlite3.OperationalError as exc:
            if not _is_full(exc):
                raise
            with self._lock:
                freed = self.reserve.release()
            if not freed:
                raise
            return write()

    def write_problem(self) -> str | None:
        """Why a new session could not be recorded now (a full disk), or None."""
        with self._lock:
            return self.reserve.problem()

    def _reclaim_space(self) -> None:
        # On failure the free pages are simply reused by later writes.
        with self._lock, suppress(sqlite3.Error):
            self._conn.execute("PRAGMA incremental_vacuum").fetchall()
