"""Appending samples and events to running sessions (the recorder's side of the store)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from control_core.contract import Event
from sessions.errors import NotFoundError, StoreError
from sessions.models import SessionSummary
from sessions.status import OPEN_STATUSES
from sessions.storage.database import Database
from sessions.storage.layout import pack_chunk, samples_to_block, split_runs
from sessions.storage.sql import NumberedChunk, insert_chunks, insert_events, summary_from_chunks, write_summary


class SampleAppender(Database):
    """A :class:`Database` that records: claims a session, appends chunks and events."""

    # -- recording (used by the Recorder thread) -------------------------------------

    def claim_recording(self, session_id: int) -> tuple[float, int]:
        """Register a recorder for a running session.

        Returns:
            The session's ``period_s`` and the next free chunk index.

        Raises:
            NotFoundError: No such session.
            StoreError: It is not open (starting or running), or another recorder has it.
        """
        with self._lock:
            row = self._conn.execute(
                "SELECT status, period_s, (SELECT COALESCE(MAX(chunk_index) + 1, 0) FROM samples"
                " WHERE session_id = ?) FROM sessions WHERE id = ?",
                (session_id, session_id),
            ).fetchone()
            if row is None:
                raise NotFoundError("session", session_id)
            if row[0] not in OPEN_STATUSES:
                raise StoreError(f"session {session_id} is {row[0]}, not starting or running")
            if session_id in self._recording:
                raise StoreError(f"session {session_id} already has a recorder")
            self._recording.add(session_id)
            return float(row[1]), int(row[2])

    def release_recording(self, session_id: int) -> None:
        """Unregister the recorder of a session (safe to call twice)."""
        with self._lock:
            self._recording.discard(session_id)

    def write_batch(
        self,
        session_id: int,
        chunks: Sequence[NumberedChunk],
        events: Iterable[Event],
        summary: SessionSummary | None = None,
    ) -> None:
        """Write chunks, their overviews, events and the running summary in one commit.

        A chunk whose index exists already replaces it (the recorder's open chunk).

        Raises:
            sqlite3.Error: The write failed (disk full, read-only file...); nothing of
                the batch is stored.
        """
        with self._transaction() as conn:
            insert_chunks(conn, session_id, chunks)
            insert_events(conn, session_id, events)
            if summary is not None:
                write_summary(conn, session_id, summary)

    def append_events(self, session_id: int, events: Iterable[Event]) -> None:
        """Store events of a session (one commit)."""
        with self._transaction() as conn:
            insert_events(conn, session_id, events)

    def append_samples(self, session_id: int, samples: Sequence[Sequence[float]], *, chunk_ticks: int = 1000) -> int:
        """Write samples of a running session directly, without a recorder thread.

        For batch simulations (which run far faster than real time) and imports: the
        samples are packed in full chunks of ``chunk_ticks`` and committed 64 chunks
        per transaction; the session's running summary is updated. Finish the session
        with :meth:`finish_session` afterwards.

        Returns:
            The number of samples written.

        Raises:
            NotFoundError: No such session.
            StoreError: The session is not running, or a recorder is writing it.
            ValueError: A sample does not have the fields of ``SAMPLE_FIELDS``.
        """
        period_s, next_index = self.claim_recording(session_id)
        try:
            pieces = [
                run[i : i + chunk_ticks]
                for run in split_runs(samples_to_block(samples))
                for i in range(0, len(run), chunk_ticks)
            ]
            for start in range(0, len(pieces), 64):
                chunks = [
                    NumberedChunk(next_index + start + i, pack_chunk(piece, period_s))
                    for i, piece in enumerate(pieces[start : start + 64])
                ]
                with self._transaction() as conn:
                    insert_chunks(conn, session_id, chunks)
                    write_summary(conn, session_id, summary_from_chunks(conn, session_id, period_s)[0])
        finally:
            self.release_recording(session_id)
        return sum(len(p) for p in pieces)
