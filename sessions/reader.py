"""Read-only queries: subjects, session history, events, samples for plots and export.

Concurrency: a :class:`SessionReader` holds one read-only connection and serialises
its calls with a lock, so it may be shared between threads; for parallel reads open
one reader per thread (connections are cheap). Each call sees the data committed when
it starts; the recorder's commits never block a reader (WAL).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Self

import numpy as np

from control_core.actuators.profile import DeviceProfile
from control_core.contract import error_rad
from sessions.errors import InvalidValueError, NotFoundError, SchemaError
from sessions.export import write_csv
from sessions.models import EventRecord, SampleColumns, SessionInfo, Subject
from sessions.plant_models import IdentificationRecord, SubjectModel
from sessions.status import SessionStatus
from sessions.storage.clinical_reads import ClinicalReads
from sessions.storage.connection import connect_reader
from sessions.storage.layout import ChunkColumns, ChunkHeader, find_gaps, unpack_chunk
from sessions.storage.migrations import LATEST_VERSION, check_not_newer
from sessions.storage.model_sql import IDENTIFICATION_COLUMNS, MODEL_COLUMNS, identification_from_row, model_from_row
from sessions.storage.overview import (
    OVERVIEW_FIELDS,
    OVERVIEW_STEP_TICKS,
    Entries,
    overview_values,
    reduce_entries,
    samples_as_entries,
    unpack_entries,
)
from sessions.storage.sql import (
    SESSION_COLUMNS,
    SESSION_FROM,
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


class SessionReader(ClinicalReads):
    """Read-only access to a session database.

    Args:
        path: An existing database file at the current schema version.

    Raises:
        NotFoundError: The file does not exist.
        SchemaError: The file is older (open it once with ``SessionStore`` to migrate)
            or newer than this software.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path).expanduser()
        self._conn = connect_reader(self.path)
        self._lock = threading.RLock()
        try:
            version = check_not_newer(self._conn)
            if version < LATEST_VERSION:
                raise SchemaError(
                    f"database schema version {version} is older than {LATEST_VERSION}; "
                    "open it with SessionStore once to migrate it"
                )
        except BaseException:
            self._conn.close()
            raise

    def close(self) -> None:
        """Close the connection (safe to call twice)."""
        with self._lock:
            self._conn.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _all(self, sql: str, params: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
        with self._lock:
            return list(self._conn.execute(sql, params).fetchall())

    def _one(self, sql: str, params: tuple[Any, ...]) -> tuple[Any, ...] | None:
        with self._lock:
            row = self._conn.execute(sql, params).fetchone()
            return None if row is None else tuple(row)

    # -- subjects --------------------------------------------------------------------

    def get_subject(self, subject_id: int) -> Subject:
        """One subject. Raises :class:`NotFoundError`."""
        row = self._one(f"SELECT {SUBJECT_COLUMNS} FROM subjects WHERE id = ?", (subject_id,))
        if row is None:
            raise NotFoundError("subject", subject_id)
        return subject_from_row(row)

    def get_subject_by_code(self, code: str) -> Subject:
        """One subject by code (case-insensitive). Raises :class:`NotFoundError`."""
        row = self._one(f"SELECT {SUBJECT_COLUMNS} FROM subjects WHERE code = ?", (code.strip(),))
        if row is None:
            raise NotFoundError("subject", code)
        return subject_from_row(row)

    def list_subjects(self, *, limit: int = 100, offset: int = 0, search: str | None = None) -> list[Subject]:
        """Subjects ordered by code; ``search``: only those whose code, diagnosis or notes contain it (any case)."""
        where, params = "", tuple[str, ...]()
        if search:
            pattern = "%" + search.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"
            where = " WHERE code LIKE ? ESCAPE '\\' OR diagnosis LIKE ? ESCAPE '\\' OR notes LIKE ? ESCAPE '\\'"
            params = (pattern, pattern, pattern)
        rows = self._all(
            f"SELECT {SUBJECT_COLUMNS} FROM subjects{where} ORDER BY code LIMIT ? OFFSET ?",
            (*params, page_limit(limit), max(0, int(offset))),
        )
        return [subject_from_row(r) for r in rows]

    # -- subject models and identifications ------------------------------------------

    def subject_models(self, subject_id: int) -> list[SubjectModel]:
        """Every version of a subject's model, oldest first (the last is current)."""
        self.get_subject(subject_id)
        rows = self._all(
            f"SELECT {MODEL_COLUMNS} FROM subject_models WHERE subject_id = ? ORDER BY version", (subject_id,)
        )
        return [model_from_row(r) for r in rows]

    def current_model(self, subject_id: int) -> SubjectModel:
        """The current version of a subject's model. Raises :class:`NotFoundError`."""
        row = self._one(
            f"SELECT {MODEL_COLUMNS} FROM subject_models WHERE subject_id = ? ORDER BY version DESC LIMIT 1",
            (subject_id,),
        )
        if row is None:
            raise NotFoundError("model of subject", subject_id)
        return model_from_row(row)

    def get_identification(self, identification_id: int) -> IdentificationRecord:
        """One identification. Raises :class:`NotFoundError`."""
        row = self._one(
            f"SELECT {IDENTIFICATION_COLUMNS} FROM identifications AS i WHERE i.id = ?", (identification_id,)
        )
        if row is None:
            raise NotFoundError("identification", identification_id)
        return identification_from_row(row)

    def list_identifications(
        self, *, session_id: int | None = None, subject_id: int | None = None
    ) -> list[IdentificationRecord]:
        """Identifications of a session or a subject, oldest first."""
        column, value = ("i.session_id", session_id) if session_id is not None else ("i.subject_id", subject_id)
        rows = self._all(
            f"SELECT {IDENTIFICATION_COLUMNS} FROM identifications AS i WHERE {column} = ? ORDER BY i.id", (value,)
        )
        return [identification_from_row(r) for r in rows]

    # -- the device ------------------------------------------------------------------

    def device_profile(self) -> DeviceProfile:
        """The device's profile (the defaults until one is saved)."""
        row = self._one(
            "SELECT motor_model, firmware, motor_id, angle_offset_rad, direction, torque_scale, zeroed_at"
            " FROM device_profile WHERE id = 1",
            (),
        )
        return DeviceProfile() if row is None else DeviceProfile(*row)

    # -- sessions --------------------------------------------------------------------

    def get_session(self, session_id: int) -> SessionInfo:
        """One session. Raises :class:`NotFoundError`."""
        row = self._one(f"SELECT {SESSION_COLUMNS}{SESSION_FROM} WHERE s.id = ?", (session_id,))
        if row is None:
            raise NotFoundError("session", session_id)
        return session_from_row(row)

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
    ) -> list[SessionInfo]:
        """Sessions, newest first (by ``started_at``, then id), filtered and paged.

        Args:
            subject_id: Only this subject's sessions.
            status: Only this status.
            controller: Only this controller (exact, case-sensitive).
            since: Started at or after this time (datetime, ISO text or Unix seconds;
                naive values are local time).
            until: Started strictly before this time.
            limit: Page size (1-1000).
            offset: Sessions to skip.
        """
        where, params = session_filter(subject_id, status, controller, since, until)
        rows = self._all(
            f"SELECT {SESSION_COLUMNS}{SESSION_FROM}{where} ORDER BY s.started_at DESC, s.id DESC LIMIT ? OFFSET ?",
            (*params, page_limit(limit), max(0, int(offset))),
        )
        return [session_from_row(r) for r in rows]

    def count_sessions(
        self,
        *,
        subject_id: int | None = None,
        status: SessionStatus | str | None = None,
        controller: str | None = None,
        since: datetime | str | float | None = None,
        until: datetime | str | float | None = None,
    ) -> int:
        """How many sessions :meth:`list_sessions` would page through."""
        where, params = session_filter(subject_id, status, controller, since, until)
        row = self._one(f"SELECT COUNT(*){SESSION_FROM}{where}", params)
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
                yield unpack_chunk(data, first_tick, n, period_s)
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
        return unpack_entries([data for _, data in rows])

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


__all__ = ["OVERVIEW_FIELDS", "RAW_DECIMATION_MAX_SAMPLES", "SessionReader"]
