"""Reads of the therapist's records: patients' last sessions, protocols, notes, progress.

:class:`ClinicalReads` is a part of :class:`~sessions.reader.SessionReader` (reach it
through ``store.queries``); it uses the reader's connection and lock.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Protocol

from sessions.errors import NotFoundError
from sessions.models import Protocol as ProtocolRecord
from sessions.models import SessionInfo, SessionMetrics, SessionNotes, Subject
from sessions.status import UNEXERCISED, SessionStatus
from sessions.storage.layout import ChunkColumns
from sessions.storage.metrics import METRIC_COLUMNS, metrics_from_row, metrics_of
from sessions.storage.values import from_db_time, loads_json

PROTOCOL_COLUMNS = "id, name, subject_id, description, settings, created_at, updated_at, uuid"
_PAGE = 500


@dataclass(frozen=True, slots=True)
class LastSession:
    """A patient's latest session: its id, start and status."""

    id: int
    started_at: datetime
    status: str

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {"id": self.id, "started_at": self.started_at.isoformat(), "status": self.status}


@dataclass(frozen=True, slots=True)
class ProgressEntry:
    """One session of a patient's progress: its record, its measures, the therapist's notes."""

    session: SessionInfo
    metrics: SessionMetrics
    notes: SessionNotes


class _Reader(Protocol):
    PROTOCOL_SELECT: str
    PROTOCOL_ID: str
    PROTOCOL_SUBJECT: str
    NOTES_SELECT: str

    def _all(self, sql: str, params: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]: ...
    def _one(self, sql: str, params: tuple[Any, ...]) -> tuple[Any, ...] | None: ...
    def _period(self, session_id: int) -> float: ...
    def iter_chunks(
        self, session_id: int, t0_s: float | None = None, t1_s: float | None = None
    ) -> Iterator[ChunkColumns]: ...
    def list_sessions(
        self,
        *,
        subject_id: int | None = None,
        status: SessionStatus | str | None = None,
        controller: str | None = None,
        since: datetime | str | float | None = None,
        until: datetime | str | float | None = None,
        limit: int = 50,
        offset: int = 0,
    ) -> list[SessionInfo]: ...
    def get_subject(self, subject_id: int) -> Subject: ...
    def session_metrics(self, session_id: int) -> SessionMetrics: ...
    def get_notes(self, session_id: int) -> SessionNotes: ...


def protocol_from_row(row: Sequence[Any]) -> ProtocolRecord:
    created, updated = from_db_time(row[5]), from_db_time(row[6])
    assert created is not None and updated is not None
    return ProtocolRecord(row[0], row[1], row[2], row[3], loads_json(row[4], {}), created, updated, row[7])


class ClinicalReads:
    """Queries of patients' records (mixed into :class:`~sessions.reader.SessionReader`).

    The class attributes are the parts of the queries that differ in the clinic's
    database (:class:`sessions.clinic.reader.ClinicReader`), where protocols name their
    patient by uuid and a session's notes are found by the session's uuid.
    """

    PROTOCOL_SELECT = f"SELECT {PROTOCOL_COLUMNS} FROM protocols WHERE 1 = 1"
    """The protocols, as :data:`PROTOCOL_COLUMNS`; conditions follow with ``AND``."""
    PROTOCOL_ID = "id"
    PROTOCOL_SUBJECT = "subject_id"
    NOTES_SELECT = (
        "SELECT note, borg_cr10, pain_nrs, therapist_initials, updated_at FROM session_notes WHERE session_id = ?"
    )
    """A session's notes by the session's id."""

    def last_sessions(self: _Reader, subject_ids: Sequence[int]) -> dict[int, LastSession]:
        """The latest session of each of ``subject_ids`` that has one."""
        out: dict[int, LastSession] = {}
        ids = list(subject_ids)
        for start in range(0, len(ids), _PAGE):
            part = ids[start : start + _PAGE]
            marks = ", ".join("?" * len(part))
            rows = self._all(
                "SELECT s.subject_id, s.id, s.started_at, s.status FROM sessions AS s"
                f" WHERE s.subject_id IN ({marks}) AND s.id = (SELECT x.id FROM sessions AS x"
                " WHERE x.subject_id = s.subject_id ORDER BY x.started_at DESC, x.id DESC LIMIT 1)",
                tuple(part),
            )
            for subject_id, session_id, started, status in rows:
                moment = from_db_time(started)
                assert moment is not None
                out[int(subject_id)] = LastSession(int(session_id), moment, str(status))
        return out

    # -- protocols -------------------------------------------------------------------

    def get_protocol(self: _Reader, protocol_id: int) -> ProtocolRecord:
        """One protocol. Raises :class:`NotFoundError`."""
        row = self._one(f"{self.PROTOCOL_SELECT} AND {self.PROTOCOL_ID} = ?", (protocol_id,))
        if row is None:
            raise NotFoundError("protocol", protocol_id)
        return protocol_from_row(row)

    def list_protocols(self: _Reader, *, subject_id: int | None = None, shared: bool = True) -> list[ProtocolRecord]:
        """Protocols by name: the shared ones (when ``shared``) and, given ``subject_id``, that patient's."""
        clauses = []
        params: list[Any] = []
        if shared:
            clauses.append(f"{self.PROTOCOL_SUBJECT} IS NULL")
        if subject_id is not None:
            clauses.append(f"{self.PROTOCOL_SUBJECT} = ?")
            params.append(subject_id)
        if not clauses:
            return []
        rows = self._all(
            f"{self.PROTOCOL_SELECT} AND ({' OR '.join(clauses)}) ORDER BY 2, 1",
            tuple(params),
        )
        return [protocol_from_row(r) for r in rows]

    # -- notes and measures ----------------------------------------------------------

    def get_notes(self: _Reader, session_id: int) -> SessionNotes:
        """A session's notes and ratings (empty when none were written). Raises :class:`NotFoundError`."""
        self._period(session_id)
        row = self._one(self.NOTES_SELECT, (session_id,))
        if row is None:
            return SessionNotes(session_id)
        return SessionNotes(session_id, row[0], row[1], row[2], row[3], from_db_time(row[4]))

    def session_metrics(self: _Reader, session_id: int) -> SessionMetrics:
        """A session's progress measures (stored when it closed, else computed from its samples)."""
        self._period(session_id)
        row = self._one(f"SELECT {METRIC_COLUMNS} FROM session_metrics WHERE session_id = ?", (session_id,))
        if row is not None:
            return metrics_from_row(row)
        return metrics_of(self.iter_chunks(session_id))

    def progress(
        self: _Reader, subject_id: int, *, since: str | float | None = None, until: str | float | None = None
    ) -> list[ProgressEntry]:
        """A patient's sessions that ended, oldest first, with their measures and notes.

        Raises:
            NotFoundError: No such patient.
        """
        self.get_subject(subject_id)
        sessions: list[SessionInfo] = []
        while True:
            page = self.list_sessions(subject_id=subject_id, since=since, until=until, limit=1000, offset=len(sessions))
            sessions.extend(page)
            if len(page) < 1000:
                break
        ended = [s for s in reversed(sessions) if s.status not in UNEXERCISED]
        return [ProgressEntry(s, self.session_metrics(s.id), self.get_notes(s.id)) for s in ended]
