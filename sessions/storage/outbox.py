"""The device's side of replication through the one writer: the outbox and the patients' cache."""

from __future__ import annotations

from typing import Any

from sessions.clinic.cache import SUBJECT_CURSOR, apply_subjects, read_cursor, write_cursor
from sessions.storage.database import Database

MAX_ERROR_CHARS = 500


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

    def subjects_cursor(self) -> int:
        """The clinic revision up to which patients were pulled."""
        with self._lock:
            return read_cursor(self._conn, SUBJECT_CURSOR)

    def apply_clinic_subjects(self, records: list[dict[str, Any]]) -> int:
        """Merge pulled patient records into the local copy; the number deferred (code taken here)."""
        with self._transaction() as conn:
            cursor, deferred = apply_subjects(conn, records)
            write_cursor(conn, SUBJECT_CURSOR, cursor)
        return deferred
