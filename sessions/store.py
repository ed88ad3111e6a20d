"""The session store: subjects and sessions, over the one writer connection.

Layers: :class:`~sessions.storage.database.Database` (the connection, migrations, transactions,
readers), :class:`~sessions.storage.appending.SampleAppender` (appending samples and events),
:class:`~sessions.storage.subject_writes.SubjectWriter` (subjects), :class:`SessionStore` (session
lifecycle, deletion). Reads go through
:attr:`SessionStore.queries` (the shared :class:`~sessions.reader.SessionReader`) or a
reader of one's own (:meth:`SessionStore.reader`).

Concurrency: a :class:`SessionStore` is thread-safe (see :mod:`sessions.storage.database`).

Only one process should record into a file at a time (two would each be consistent,
SQLite serialises them, but ``mark_unfinished_aborted`` in one would abort the other's
live session).
"""

from __future__ import annotations

import sqlite3
import uuid
from collections.abc import Iterator
from datetime import datetime
from typing import Any

from control_core.actuators.profile import DeviceProfile
from control_core.contract import PERIOD_S
from sessions.clinic.outbox import OutboxWriter
from sessions.errors import (
    InvalidValueError,
    NotFoundError,
    StoreError,
)
from sessions.models import SessionInfo, SessionSummary
from sessions.status import OPEN_STATUSES, SessionStatus
from sessions.storage.checks import (
    check_period,
    installed_version,
)
from sessions.storage.clinic_schema import queue_item
from sessions.storage.clinical_writes import ClinicalStore
from sessions.storage.layout import ChunkColumns, unpack_chunk
from sessions.storage.metrics import metrics_of, write_metrics
from sessions.storage.model_writes import ModelWriter
from sessions.storage.shared_tables import NOTES, WITHDRAWN_KIND
from sessions.storage.sql import (
    NumberedChunk,
    require,
    summary_from_chunks,
    write_summary,
)
from sessions.storage.subject_writes import SubjectWriter
from sessions.storage.values import dumps_json, loads_json, to_db_time, utc_now

ABORTED_REASON = "process ended before the session finished (found running at startup)"

_CHUNK_PAGE = 64


class SessionStore(SubjectWriter, ModelWriter, ClinicalStore, OutboxWriter):
    """Subjects, sessions, samples and events in one SQLite file.

    Args:
        path: Database file; created (with its folders) on first use unless ``create``
            is false. Pending migrations are applied on open.
        create: Create a missing file. When false, a missing file raises
            :class:`NotFoundError`.

    Raises:
        SchemaError: The file was written by newer software.
    """

    # -- sessions --------------------------------------------------------------------

    def create_session(
        self,
        subject_id: int | None,
        config: dict[str, Any],
        *,
        controller: str | None = None,
        trajectory_kind: str | None = None,
        backend: str | None = None,
        software_version: str | None = None,
        period_s: float | None = None,
        started_at: datetime | None = None,
        starting: bool = False,
    ) -> int:
        """Open a session in status ``running`` (``starting`` with ``starting``); returns its id.

        A session start writes its row ``starting``, before its loop runs; the row then
        becomes ``running`` (:meth:`mark_running`) or is closed ``refused``
        (:meth:`finish_session`): nothing is deleted to undo a start. A recording made
        in one piece (an import, a bench) opens its row ``running``.

        The searchable columns default to the same-named top-level entries of
        ``config`` when they are not given (``period_s`` finally to the loop's default, ``PERIOD_S``).

        Args:
            subject_id: The subject, or None for a session without one (demo, bench).
            config: Everything needed to know what ran (JSON-serialisable).
            controller: Controller name ("APSMC", "PID"...).
            trajectory_kind: Trajectory name ("sine", ...).
            backend: Actuator backend name ("sim", "can"...).
            software_version: Defaults to the installed package version.
            period_s: Loop period; ``t_s`` of samples is stored relative to it.
            started_at: Wall-clock start (default: now).
            starting: Open it ``starting`` (a start whose loop has not run yet).

        Raises:
            NotFoundError: ``subject_id`` does not exist.
            InvalidValueError: ``config`` is not a mapping or ``period_s`` not positive.
        """
        if not isinstance(config, dict):
            raise InvalidValueError("config must be a mapping")

        def pick(value: Any, key: str) -> Any:
            return config.get(key) if value is None else value

        period = check_period(pick(period_s, "period_s") or PERIOD_S)
        named = ((controller, "controller"), (trajectory_kind, "trajectory_kind"), (backend, "backend"))
        texts = [pick(value, key) for value, key in named]
        row = (
            subject_id,
            dumps_json(config),
            *(None if t is None else str(t) for t in texts),
            software_version or str(config.get("software_version") or installed_version()),
            period,
            str(SessionStatus.STARTING if starting else SessionStatus.RUNNING),
            to_db_time(started_at or utc_now()),
            str(uuid.uuid4()),
        )
        with self._transaction() as conn:
            if subject_id is not None:
                require(conn, "subjects", "subject", subject_id)
            cursor = conn.execute(
                "INSERT INTO sessions (subject_id, config, controller, trajectory_kind, backend,"
                " software_version, period_s, status, started_at, uuid) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                row,
            )
        return int(cursor.lastrowid or 0)

    def mark_running(self, session_id: int) -> bool:
        """A ``starting`` session's loop has started: the row becomes ``running``.

        Returns:
            False when it was no longer ``starting``: a loop that ended at once (an
            e-stop pressed during the start) may have had its row closed already.

        Raises:
            NotFoundError: No such session.
        """
        with self._transaction() as conn:
            require(conn, "sessions", "session", session_id)
            return bool(
                conn.execute(
                    "UPDATE sessions SET status = ? WHERE id = ? AND status = ?",
                    (str(SessionStatus.RUNNING), session_id, str(SessionStatus.STARTING)),
                ).rowcount
            )

    def finish_session(
        self,
        session_id: int,
        status: SessionStatus | str,
        reason: str = "",
        *,
        summary: SessionSummary | None = None,
        timing: dict[str, Any] | None = None,
        ended_at: datetime | None = None,
    ) -> SessionInfo:
        """Close an open (starting or running) session with its final status and summary.

        Args:
            session_id: The session.
            status: Any status but ``starting`` and ``running``.
            reason: Why it ended (free text: "completed", the fault...).
            summary: The metrics; None computes them from the recorded chunks.
            timing: Loop timing statistics (stored as JSON).
            ended_at: Wall-clock end (default: now).

        Raises:
            NotFoundError: No such session.
            StoreError: The session is not running any more.
            InvalidValueError: ``status`` is ``starting``, ``running`` or unknown.
        """
        try:
            final = SessionStatus(status)
        except ValueError:
            raise InvalidValueError(f"unknown session status {status!r}") from None
        if final in OPEN_STATUSES:
            raise InvalidValueError(f"a session cannot be finished as {str(final)!r}")
        end = to_db_time(ended_at or utc_now())
        with self._transaction() as conn:
            self._finish(conn, session_id, final, reason, summary, timing, end)
        return self.queries.get_session(session_id)

    def _finish(
        self,
        conn: sqlite3.Connection,
        session_id: int,
        status: SessionStatus,
        reason: str,
        summary: SessionSummary | None,
        timing: dict[str, Any] | None,
        ended_at: str | None,
    ) -> None:
        row = conn.execute(
            "SELECT status, period_s, started_at, uuid FROM sessions WHERE id = ?", (session_id,)
        ).fetchone()
        if row is None:
            raise NotFoundError("session", session_id)
        current, period_s, started_at, session_uuid = row
        if current not in OPEN_STATUSES:
            raise StoreError(f"session {session_id} is already {current}")
        computed, span_s = summary_from_chunks(conn, session_id, period_s)
        summary = summary or computed
        if ended_at is None:  # aborted: estimate the end from the samples
            start = datetime.fromisoformat(started_at).timestamp()
            ended_at = to_db_time(start + (span_s or 0.0))
        if span_s is None:
            span_s = datetime.fromisoformat(ended_at).timestamp() - datetime.fromisoformat(started_at).timestamp()
        write_summary(conn, session_id, summary)
        write_metrics(conn, session_id, metrics_of(_chunks(conn, session_id, period_s)))
        conn.execute(
            "UPDATE sessions SET status = ?, reason = ?, ended_at = ?, duration_s = ?, timing = ? WHERE id = ?",
            (str(status), str(reason), ended_at, span_s, dumps_json(timing or {}), session_id),
        )
        queue_item(conn, "session", session_uuid)  # a finished session is sent to the clinic

    def mark_unfinished_aborted(self, reason: str = ABORTED_REASON) -> list[int]:
        """Mark every session still open (``starting`` or ``running``) as ``aborted`` (call once at startup).

        The samples stay; the summary is recomputed from them and ``ended_at`` is
        estimated as start plus the recorded span. Sessions this store is recording
        right now are left alone.

        Returns:
            The ids of the sessions marked.
        """
        with self._transaction() as conn:
            open_ = sorted(OPEN_STATUSES)
            marks = ", ".join("?" * len(open_))
            ids = [r[0] for r in conn.execute(f"SELECT id FROM sessions WHERE status IN ({marks})", open_)]
            ids = [i for i in ids if i not in self._recording]
            for session_id in ids:
                self._finish(conn, session_id, SessionStatus.ABORTED, reason, None, None, None)
        return ids

    def update_config(self, session_id: int, **entries: Any) -> None:
        """Add entries to a session's stored configuration (e.g. the file its trace went to).

        Raises:
            NotFoundError: No such session.
        """
        with self._transaction() as conn:
            row = conn.execute("SELECT config FROM sessions WHERE id = ?", (session_id,)).fetchone()
            if row is None:
                raise NotFoundError("session", session_id)
            config = {**loads_json(row[0], {}), **entries}
            conn.execute("UPDATE sessions SET config = ? WHERE id = ?", (dumps_json(config), session_id))

    # -- the device ------------------------------------------------------------------

    def device_profile(self) -> DeviceProfile:
        """This device's profile (the defaults until one is saved)."""
        return self.queries.device_profile()

    def save_device_profile(self, profile: DeviceProfile) -> DeviceProfile:
        """Store this device's profile (replacing the one before)."""
        with self._transaction() as conn:
            conn.execute(
                "INSERT INTO device_profile (id, motor_model, firmware, motor_id, angle_offset_rad, direction,"
                " torque_scale, zeroed_at, updated_at) VALUES (1, ?, ?, ?, ?, ?, ?, ?, ?)"
                " ON CONFLICT (id) DO UPDATE SET motor_model = excluded.motor_model,"
                " firmware = excluded.firmware, motor_id = excluded.motor_id,"
                " angle_offset_rad = excluded.angle_offset_rad, direction = excluded.direction,"
                " torque_scale = excluded.torque_scale, zeroed_at = excluded.zeroed_at,"
                " updated_at = excluded.updated_at",
                (
                    profile.motor_model,
                    profile.firmware,
                    profile.motor_id,
                    profile.angle_offset_rad,
                    profile.direction,
                    profile.torque_scale,
                    profile.zeroed_at,
                    to_db_time(utc_now()),
                ),
            )
            queue_item(conn, "device_profile", "profile")
        return profile

    def delete_session(self, session_id: int) -> None:
        """Delete a session with its samples and events.

        A session the clinic database never got (its upload still queued, or never
        finished) takes its notes with it there too: they may have gone up alone.
        A session the clinic has stays there.

        Raises:
            NotFoundError: No such session.
            StoreError: It is being recorded right now.
        """
        with self._transaction() as conn:
            require(conn, "sessions", "session", session_id)
            if session_id in self._recording:
                raise StoreError(f"session {session_id} is being recorded")
            session_uuid, status = conn.execute(
                "SELECT uuid, status FROM sessions WHERE id = ?", (session_id,)
            ).fetchone()
            queued = conn.execute("DELETE FROM outbox WHERE kind = 'session' AND ref = ?", (session_uuid,)).rowcount
            if queued or status in OPEN_STATUSES:
                self._withdraw_notes(conn, str(session_uuid))
            conn.execute("DELETE FROM sessions WHERE id = ?", (session_id,))
        self._reclaim_space()

    @staticmethod
    def _withdraw_notes(conn: sqlite3.Connection, session_uuid: str) -> None:
        """Forget a never-uploaded session's note edits here, and have the clinic drop those it got."""
        edits = f"SELECT edit_uuid FROM {NOTES.local_edits} WHERE {NOTES.record_column} = ?"
        conn.execute(f"DELETE FROM outbox WHERE kind = ? AND ref IN ({edits})", (NOTES.kind, session_uuid))
        gone = conn.execute(f"DELETE FROM {NOTES.local_edits} WHERE {NOTES.record_column} = ?", (session_uuid,))
        if gone.rowcount:
            queue_item(conn, WITHDRAWN_KIND, session_uuid)


def _chunks(conn: sqlite3.Connection, session_id: int, period_s: float) -> Iterator[ChunkColumns]:
    """A session's decoded chunks in order, a page at a time (the writer's connection)."""
    after = -1
    while True:
        rows = conn.execute(
            "SELECT chunk_index, first_tick, n, data FROM samples WHERE session_id = ? AND chunk_index > ?"
            " ORDER BY chunk_index LIMIT ?",
            (session_id, after, _CHUNK_PAGE),
        ).fetchall()
        for chunk_index, first_tick, n, data in rows:
            after = chunk_index
            yield unpack_chunk(data, first_tick, n, period_s)
        if len(rows) < _CHUNK_PAGE:
            return


__all__ = ["ABORTED_REASON", "NumberedChunk", "SessionStore"]
