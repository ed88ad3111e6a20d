"""The history queries, written once over two stores: the device's SQLite and the clinic's PostgreSQL.

:class:`HistoryQueries` holds every read of the history (subjects, session list and
detail, events, progress of a subject, decimated plot, full-resolution window, CSV
export) as SQL with ``?`` parameters over the same tables and columns in both
databases. A backend gives it three things: ``_all`` / ``_one`` (run a statement on its
connection; PostgreSQL's turns ``?`` into ``%s``), the SQL of the sessions' ``FROM``
with the subject joined, and the expression of the recording device's id.

Implementations: :class:`sessions.reader.SessionReader` (SQLite, the device) and
:class:`sessions.clinic.reader.ClinicReader` (PostgreSQL, the clinic). The same test
suite runs against both (``tests/sessions/test_history_backends.py``).
"""

from __future__ import annotations

import os
import threading
from abc import ABC, abstractmethod
from collections.abc import Iterator
from datetime import datetime
from types import TracebackType
from typing import IO, Any, ClassVar, Self

import numpy as np

from control_core.contract import error_rad
from sessions.errors import InvalidValueError, NotFoundError
from sessions.export import write_csv
from sessions.models import EventRecord, SampleColumns, SessionInfo, Subject
from sessions.status import SessionStatus
from sessions.storage.layout import ChunkColumns, ChunkHeader, find_gaps, unpack_chunk
from sessions.storage.overview import (
    OVERVIEW_STEP_TICKS,
    Entries,
    overview_values,
    reduce_entries,
    samples_as_entries,
    unpack_entries,
)
from sessions.storage.sql import (
    SESSION_COLUMNS,
    SUBJECT_COLUMNS,
    event_kind,
    full_columns,
    page_limit,
    session_filter,
    session_from_row,
    subject_from_row,
    take_entries,
)
from sessions.storage.values import loads_json

_PAGE_CHUNKS = 64

RAW_DECIMATION_MAX_SAMPLES = 25_000
"""Longer sessions are decimated from the overview, shorter ones from their samples."""

TimeBound = datetime | str | float | None


class HistoryQueries(ABC):
    """Read-only history queries over one connection (calls are serialised by a lock).

    Subclasses set :attr:`SESSION_FROM`, :attr:`DEVICE_ID` and :attr:`SUBJECTS_SHOWN`
    and implement :meth:`_execute_all`, :meth:`_execute_one` and :meth:`close`.
    """

    SESSION_FROM: ClassVar[str]
    """``FROM sessions AS s`` with ``subj`` (the subject) joined and whatever DEVICE_ID needs."""
    DEVICE_ID: ClassVar[str]
    """SQL expression of the recording device's id in :attr:`SESSION_FROM`."""
    SUBJECTS_SHOWN: ClassVar[str] = "1 = 1"
    """Condition on ``subjects`` rows that are listed (not merged into another)."""

    def __init__(self) -> None:
        self._lock = threading.RLock()

    @abstractmethod
    def _execute_all(self, sql: str, params: tuple[Any, ...]) -> list[tuple[Any, ...]]:
        """Run ``sql`` (``?`` parameters) and return every row."""

    @abstractmethod
    def _execute_one(self, sql: str, params: tuple[Any, ...]) -> tuple[Any, ...] | None:
        """Run ``sql`` (``?`` parameters) and return the first row, or None."""

    @abstractmethod
    def close(self) -> None:
        """Close the connection (safe to call twice)."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _all(self, sql: str, params: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
        with self._lock:
            return self._execute_all(sql, params)

    def _one(self, sql: str, params: tuple[Any, ...]) -> tuple[Any, ...] | None:
        with self._lock:
            return self._execute_one(sql, params)

    # -- subjects --------------------------------------------------------------------

    def get_subject(self, subject_id: int) -> Subject:
        """One subject. Raises :class:`NotFoundError`."""
        row = self._one(f"SELECT {SUBJECT_COLUMNS} FROM subjects WHERE id = ?", (subject_id,))
        if row is None:
            raise NotFoundError("subject", subject_id)
        return subject_from_row(row)

    def get_subject_by_code(self, code: str) -> Subject:
        """One subject by code (case-insensitive). Raises :class:`NotFoundError`."""
        row = self._one(
            f"SELECT {SUBJECT_COLUMNS} FROM subjects WHERE lower(code) = lower(?) AND {self.SUBJECTS_SHOWN}"
            " ORDER BY id LIMIT 1",
            (code.strip(),),
        )
        if row is None:
            raise NotFoundError("subject", code)
        return subject_from_row(row)

    def list_subjects(self, *, limit: int = 100, offset: int = 0, search: str | None = None) -> list[Subject]:
        """Subjects ordered by code (ignoring case); ``search``: those whose code, diagnosis or notes contain it."""
        where, params = "", tuple[str, ...]()
        if search:
            pattern = "%" + search.lower().replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"
            like = " LIKE ? ESCAPE '\\'"
            where = f" AND (lower(code){like} OR lower(diagnosis){like} OR lower(notes){like})"
            params = (pattern, pattern, pattern)
        rows = self._all(
            f"SELECT {SUBJECT_COLUMNS} FROM subjects WHERE {self.SUBJECTS_SHOWN}{where}"
            " ORDER BY lower(code), id LIMIT ? OFFSET ?",
            (*params, page_limit(limit), max(0, int(offset))),
        )
        return [subject_from_row(r) for r in rows]

    # -- sessions --------------------------------------------------------------------

    def _columns(self) -> str:
        return f"{SESSION_COLUMNS}, {self.DEVICE_ID}"

    def get_session(self, session_id: int) -> SessionInfo:
        """One session. Raises :class:`NotFoundError`."""
        row = self._one(f"SELECT {self._columns()}{self.SESSION_FROM} WHERE s.id = ?", (session_id,))
        if row is None:
            raise NotFoundError("session", session_id)
        return session_from_row(row)

    def _filter(
        self,
        device_id: str | None,
        subject_id: int | None,
        status: SessionStatus | str | None,
        controller: str | None,
        since: TimeBound,
        until: TimeBound,
    ) -> tuple[str, tuple[Any, ...]]:
        device = None if device_id is None else (self.DEVICE_ID, str(device_id))
        return session_filter(subject_id, status, controller, since, until, device=device)

    def list_sessions(
        self,
        *,
        subject_id: int | None = None,
        status: SessionStatus | str | None = None,
        controller: str | None = None,
        since: TimeBound = None,
        until: TimeBound = None,
        device_id: str | None = None,
        limit: int = 50,
        offset: int = 0,
    ) -> list[SessionInfo]:
        """Sessions, newest first (by ``started_at``, then id), filtered and paged.

        Args:
            subject_id: Only this subject's sessions.
            status: Only this status.
            controller: Only this controller (exact, case-sensitive).
            since: Started at or after this time (datetime, ISO text or Unix seconds;
                naive values are local time).
            until: Started strictly before this time.
            device_id: Only sessions recorded by this device.
            limit: Page size (1-1000).
            offset: Sessions to skip.
        """
        where, params = self._filter(device_id, subject_id, status, controller, since, until)
        rows = self._all(
            f"SELECT {self._columns()}{self.SESSION_FROM}{where}"
            " ORDER BY s.started_at DESC, s.id DESC LIMIT ? OFFSET ?",
            (*params, page_limit(limit), max(0, int(offset))),
        )
        return [session_from_row(r) for r in rows]

    def count_sessions(
        self,
        *,
        subject_id: int | None = None,
        status: SessionStatus | str | None = None,
        controller: str | None = None,
        since: TimeBound = None,
        until: TimeBound = None,
        device_id: str | None = None,
    ) -> int:
        """How many sessions :meth:`list_sessions` would page through."""
        where, params = self._filter(device_id, subject_id, status, controller, since, until)
        row = self._one(f"SELECT COUNT(*){self.SESSION_FROM}{where}", params)
        return int(row[0]) if row else 0

    def list_events(self, session_id: int) -> list[EventRecord]:
        """A session's events in tick order. Raises :class:`NotFoundError`."""
        self._period(session_id)
        rows = self._all(
            "SELECT id, session_id, kind, tick, t_s, reason, data, wall_time_s FROM events"
            " WHERE session_id = ? ORDER BY tick, id",
            (session_id,),
        )
        return [EventRecord(r[0], r[1], event_kind(r[2]), r[3], r[4], r[5], loads_json(r[6], {}), r[7]) for r in rows]

    # -- samples ---------------------------------------------------------------------

    def _period(self, session_id: int) -> float:
        row = self._one("SELECT period_s FROM sessions WHERE id = ?", (session_id,))
        if row is None:
            raise NotFoundError("session", session_id)
        return float(row[0])

    def chunk_headers(self, session_id: int) -> list[ChunkHeader]:
        """Row headers of a session's chunks in order (no sample data)."""
        self._period(session_id)
        rows = self._all(
            "SELECT chunk_index, first_tick, n FROM samples WHERE session_id = ? ORDER BY chunk_index",
            (session_id,),
        )
        return [ChunkHeader(*r) for r in rows]

    def find_gaps(self, session_id: int) -> list[tuple[int, int]]:
        """Missing tick ranges ``(first_missing_tick, n_missing)`` between chunks."""
        return find_gaps(self.chunk_headers(session_id))

    def iter_chunks(
        self, session_id: int, t0_s: float | None = None, t1_s: float | None = None
    ) -> Iterator[ChunkColumns]:
        """Decoded chunks in order, optionally only those overlapping ``[t0_s, t1_s]``.

        Chunks are fetched a page at a time (no read transaction is held between
        pages), so memory stays bounded whatever the session length.
        """
        period_s = self._period(session_id)
        low = -np.inf if t0_s is None else float(t0_s)
        high = np.inf if t1_s is None else float(t1_s)
        after = -1
        while True:
            rows = self._all(
                "SELECT chunk_index, first_tick, n, data FROM samples WHERE session_id = ?"
                " AND chunk_index > ? AND t1_s >= ? AND t0_s <= ? ORDER BY chunk_index LIMIT ?",
                (session_id, after, low, high, _PAGE_CHUNKS),
            )
            for chunk_index, first_tick, n, data in rows:
                after = chunk_index
                yield unpack_chunk(bytes(data), first_tick, n, period_s)
            if len(rows) < _PAGE_CHUNKS:
                return

    def get_samples_window(
        self, session_id: int, t0_s: float, t1_s: float, *, max_samples: int = 2_000_000
    ) -> SampleColumns:
        """Every sample with ``t0_s <= t_s <= t1_s``, full resolution, and its ``error_rad``.

        Raises:
            NotFoundError: No such session.
            InvalidValueError: The window holds more than ``max_samples`` samples.
        """
        parts: list[ChunkColumns] = []
        count = 0
        for cols in self.iter_chunks(session_id, t0_s, t1_s):
            keep = (cols.t_s >= t0_s) & (cols.t_s <= t1_s)
            count += int(keep.sum())
            if count > max_samples:
                raise InvalidValueError(f"window holds more than {max_samples} samples")
            parts.append(ChunkColumns(cols.tick[keep], cols.t_s[keep], cols.analog[:, keep], cols.flags[keep]))
        columns = full_columns(parts)
        columns["error_rad"] = error_rad(columns["q_des_rad"], columns["q_rad"])
        return SampleColumns(columns, decimated=False, source_samples=count)

    def get_samples_decimated(self, session_id: int, points: int = 2000) -> SampleColumns:
        """A session's samples reduced to at most ``points`` points for a plot.

        Sessions of at most ``points`` samples come back whole (``decimated`` false,
        all :data:`SAMPLE_FIELDS` plus ``error_rad``). Longer ones are cut into
        ``points // 2`` buckets of consecutive ticks of near-equal width, and each
        bucket gives two points (``decimated`` true):

        - ``tick`` and ``t_s``: the bucket's first sample, then its last sample;
        - every field of :data:`~sessions.storage.overview.OVERVIEW_FIELDS` (``q_des_rad``,
          ``q_rad``, ``error_rad = q_des_rad - q_rad``, ``qd_rad_s``, ``tau_nm``,
          ``proxy_rad``, ``kp``, ``ki``, ``kd``, ``tau_h_nm``): the bucket's minimum
          and maximum of that field, in the order they occurred (NaN only when all of
          the bucket's values are NaN). A spike of a single sample is therefore always
          one of the points, placed within its bucket (at most one bucket width off);
        - ``flags``: the OR of the bucket's flags, on both points.

        Buckets without samples (tick gaps) are left out. Sessions of more than
        :data:`RAW_DECIMATION_MAX_SAMPLES` samples are reduced from the stored overview
        (no sample is decoded): the buckets are then made of whole overview groups of
        100 ticks, so a session of fewer than ``points // 2`` groups (under 100 s at
        1 kHz for 2000 points) gives one bucket per group, i.e. fewer points than
        asked (at least ``2 * 25_000 / 100 = 500``). Shorter sessions are reduced from
        their decoded samples (decoding 100 000 samples takes ~40 ms, too slow for a
        plot; 25 000 take ~10 ms).

        Raises:
            NotFoundError: No such session.
            InvalidValueError: ``points`` is below 4.
        """
        if points < 4:
            raise InvalidValueError("points must be at least 4")
        headers = self.chunk_headers(session_id)
        total = sum(h.n for h in headers)
        if total <= points:
            window = self.get_samples_window(session_id, -np.inf, np.inf)
            return SampleColumns(dict(window.columns), decimated=False, source_samples=total)
        n_buckets = points // 2
        entries = None
        if total > RAW_DECIMATION_MAX_SAMPLES:
            entries = self._overview(session_id, len(headers))
        if entries is not None:
            keys = entries.tick_first // OVERVIEW_STEP_TICKS
        else:
            parts = [
                samples_as_entries(c.tick, c.t_s, overview_values(c.analog), c.flags)
                for c in self.iter_chunks(session_id)
            ]
            entries = Entries.concatenate(parts)
            keys = entries.tick_first
        if np.any(np.diff(entries.tick_first) < 0):
            order = np.argsort(entries.tick_first, kind="stable")
            entries = take_entries(entries, order)
            keys = keys[order]
        return SampleColumns(reduce_entries(entries, keys, n_buckets), decimated=True, source_samples=total)

    def _overview(self, session_id: int, n_chunks: int) -> Entries | None:
        rows = self._all(
            "SELECT n_entries, data FROM sample_overview WHERE session_id = ? AND step_ticks = ? ORDER BY chunk_index",
            (session_id, OVERVIEW_STEP_TICKS),
        )
        if len(rows) != n_chunks:
            return None  # a chunk without overview: decode the samples instead
        return unpack_entries([bytes(data) for _, data in rows])

    def export_csv(self, session_id: int, dest: str | os.PathLike[str] | IO[str]) -> int:
        """Write a session's samples as CSV, one chunk at a time.

        The header is the :data:`SAMPLE_FIELDS` names; ``tick`` and ``flags`` are
        integers, ``t_s`` is the exact float64 (shortest repr), the float32-stored
        fields have 9 significant digits (which round-trip float32 exactly).

        Args:
            session_id: The session.
            dest: A path (created or replaced) or an open text file.

        Returns:
            The number of samples written.

        Raises:
            NotFoundError: No such session (nothing is written).
        """
        self._period(session_id)
        if isinstance(dest, (str, os.PathLike)):
            with open(dest, "w", encoding="utf-8", newline="") as handle:
                return write_csv(self.iter_chunks(session_id), handle)
        return write_csv(self.iter_chunks(session_id), dest)
