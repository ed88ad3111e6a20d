"""The device's side of replication through the one writer: the outbox and the shared records' cache."""

from __future__ import annotations

from datetime import timedelta
from typing import Any

from sessions.clinic.cache import cursor_name, read_cursor, write_cursor
from sessions.clinic.shared_cache import apply_pulled
from sessions.storage.database import Database
from sessions.storage.edit_clock import clock_offset, write_clock_offset
from sessions.storage.lww import LwwTable

MAX_ERROR_CHARS = 500

OFFSET_RESOLUTION = timedelta(milliseconds=5)
"""A measured clock offset is stored when it moved by this much (not at every round)."""


class OutboxWriter(Database):
    """A :class:`Database` whose outbox the clinic uploader empties."""

    def outbox_done(self, kind: str, refs: list[str]) -> None:
        """The clinic has these items: remove them from the outbox."""
        with self._transaction() as conn:
            conn.executemany("DELETE FROM outbox WHERE kind = ? AND ref = ?", [(kind, r) for r in refs])

    def outbox_failed(self, kind: str, ref: str, error: str) -> None:
        """An item could not be sent: count the attempt, keep the (scrubbed) reason."""
        with self._transaction() as conn:
            conn.execute(
                "UPDATE outbox SET attempts = attempts + 1, last_error = ? WHERE kind = ? AND ref = ?",
                (error[:MAX_ERROR_CHARS], kind, ref),
            )

    def set_clock_offset(self, offset: timedelta) -> None:
        """Keep the clinic's clock minus this device's (the edits' times are corrected by it)."""
        with self._lock:
            if abs(clock_offset(self._conn) - offset) < OFFSET_RESOLUTION:
                return
        with self._transaction() as conn:
            write_clock_offset(conn, offset)

    def pull_cursor(self, spec: LwwTable) -> int:
        """The clinic revision up to which a shared table was pulled."""
        with self._lock:
            return read_cursor(self._conn, cursor_name(spec))

    def apply_clinic_records(self, spec: LwwTable, records: list[dict[str, Any]]) -> int:
        """Merge pulled records into the local copy; the number deferred (a patient's code taken here,
        a protocol's patient not here)."""
        with self._transaction() as conn:
            cursor, deferred = apply_pulled(conn, spec, records)
            write_cursor(conn, cursor_name(spec), cursor)
        return deferred
