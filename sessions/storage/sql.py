"""SQL and row conversions shared by the store (writer) and the reader.

Every statement takes its values as parameters; the only text pasted into SQL is
column and table names from literals of this package.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np

from control_core.contract import ANALOG_FIELDS, SAMPLE_FIELDS, Event, EventKind
from sessions.errors import InvalidValueError, NotFoundError
from sessions.models import SessionInfo, SessionSummary, Subject
from sessions.status import SessionStatus
from sessions.storage.layout import LAYOUT_VERSION, ChunkColumns, PackedChunk, rmse
from sessions.storage.overview import OVERVIEW_STEP_TICKS, Entries
from sessions.storage.values import dumps_json, from_db_time, loads_json, to_db_time

SESSION_COLUMNS = (
    "s.id, s.subject_id, subj.code, s.status, s.reason, s.controller, s.trajectory_kind,"
    " s.backend, s.software_version, s.period_s, s.started_at, s.ended_at, s.duration_s,"
    " s.n_samples, s.rmse_rad, s.max_abs_error_rad, s.max_abs_torque_nm, s.kp_limit_s,"
    " s.ki_limit_s, s.kd_limit_s, s.timing, s.config, s.uuid"
)
"""The columns of :func:`session_from_row`; the device id's expression follows them."""
SUBJECT_COLUMNS = "id, code, body_mass_kg, height_m, plant_overrides, notes, created_at, uuid, affected_side, diagnosis"


@dataclass(frozen=True, slots=True)
class NumberedChunk:
    """A packed chunk with its index within the session."""

    chunk_index: int
    chunk: PackedChunk


def insert_chunks(conn: sqlite3.Connection, session_id: int, chunks: Sequence[NumberedChunk]) -> None:
    """Upsert chunk rows and their overview rows (an existing index is replaced)."""
    conn.executemany(
        "INSERT INTO samples (session_id, chunk_index, first_tick, n, t0_s, t1_s, layout,"
        " err_n, err_sq_sum_rad2, max_abs_err_rad, max_abs_tau_nm, n_kp_limit, n_ki_limit,"
        " n_kd_limit, data) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
        " ON CONFLICT (session_id, chunk_index) DO UPDATE SET first_tick = excluded.first_tick,"
        " n = excluded.n, t0_s = excluded.t0_s, t1_s = excluded.t1_s, layout = excluded.layout,"
        " err_n = excluded.err_n, err_sq_sum_rad2 = excluded.err_sq_sum_rad2,"
        " max_abs_err_rad = excluded.max_abs_err_rad, max_abs_tau_nm = excluded.max_abs_tau_nm,"
        " n_kp_limit = excluded.n_kp_limit, n_ki_limit = excluded.n_ki_limit,"
        " n_kd_limit = excluded.n_kd_limit, data = excluded.data",
        [
            (
                session_id,
                c.chunk_index,
                c.chunk.first_tick,
                c.chunk.n,
                c.chunk.t0_s,
                c.chunk.t1_s,
                LAYOUT_VERSION,
                c.chunk.stats.err_n,
                c.chunk.stats.err_sq_sum_rad2,
                c.chunk.stats.max_abs_err_rad,
                c.chunk.stats.max_abs_tau_nm,
                c.chunk.stats.n_kp_limit,
                c.chunk.stats.n_ki_limit,
                c.chunk.stats.n_kd_limit,
                c.chunk.data,
            )
            for c in chunks
        ],
    )
    conn.executemany(
        "INSERT INTO sample_overview (session_id, chunk_index, step_ticks, n_entries, data)"
        " VALUES (?, ?, ?, ?, ?) ON CONFLICT (session_id, chunk_index) DO UPDATE SET"
        " step_ticks = excluded.step_ticks, n_entries = excluded.n_entries, data = excluded.data",
        [(session_id, c.chunk_index, OVERVIEW_STEP_TICKS, c.chunk.overview_entries, c.chunk.overview) for c in chunks],
    )


def insert_events(conn: sqlite3.Connection, session_id: int, events: Iterable[Event]) -> None:
    conn.executemany(
        "INSERT INTO events (session_id, tick, t_s, kind, reason, data, wall_time_s) VALUES (?, ?, ?, ?, ?, ?, ?)",
        [
            (
                session_id,
                int(e.tick),
                float(e.t_s),
                str(e.kind),
                str(e.reason),
                dumps_json(e.data),
                float(e.wall_time_s),
            )
            for e in events
        ],
    )


def write_summary(conn: sqlite3.Connection, session_id: int, summary: SessionSummary) -> None:
    conn.execute(
        "UPDATE sessions SET n_samples = ?, rmse_rad = ?, max_abs_error_rad = ?,"
        " max_abs_torque_nm = ?, kp_limit_s = ?, ki_limit_s = ?, kd_limit_s = ? WHERE id = ?",
        (
            summary.n_samples,
            summary.rmse_rad,
            summary.max_abs_error_rad,
            summary.max_abs_torque_nm,
            summary.kp_limit_s,
            summary.ki_limit_s,
            summary.kd_limit_s,
            session_id,
        ),
    )


def require(conn: sqlite3.Connection, table: str, kind: str, row_id: int) -> None:
    # ``table`` is a literal of the calling module, never user input.
    if conn.execute(f"SELECT 1 FROM {table} WHERE id = ?", (row_id,)).fetchone() is None:
        raise NotFoundError(kind, row_id)


def summary_from_chunks(
    conn: sqlite3.Connection, session_id: int, period_s: float
) -> tuple[SessionSummary, float | None]:
    """A session's summary as a SQL aggregate over its chunk statistics.

    Returns:
        The summary and the span of session time covered by the samples (last minus
        first ``t_s`` plus one period; None without samples).
    """
    row = conn.execute(
        "SELECT COALESCE(SUM(n), 0), COALESCE(SUM(err_n), 0), COALESCE(SUM(err_sq_sum_rad2), 0),"
        " MAX(max_abs_err_rad), MAX(max_abs_tau_nm), COALESCE(SUM(n_kp_limit), 0),"
        " COALESCE(SUM(n_ki_limit), 0), COALESCE(SUM(n_kd_limit), 0), MIN(t0_s), MAX(t1_s)"
        " FROM samples WHERE session_id = ?",
        (session_id,),
    ).fetchone()
    n, err_n, err_sq, max_err, max_tau, n_kp, n_ki, n_kd, t0, t1 = row
    error = rmse(err_sq, err_n)
    summary = SessionSummary(
        n_samples=int(n),
        rmse_rad=None if err_n == 0 else error,
        max_abs_error_rad=max_err if err_n else None,
        max_abs_torque_nm=max_tau if n else None,
        kp_limit_s=n_kp * period_s,
        ki_limit_s=n_ki * period_s,
        kd_limit_s=n_kd * period_s,
    )
    span_s = None if t0 is None else float(t1 - t0 + period_s)
    return summary, span_s


def subject_from_row(row: tuple[Any, ...]) -> Subject:
    created = from_db_time(row[6])
    assert created is not None
    return Subject(
        id=row[0],
        code=row[1],
        body_mass_kg=row[2],
        height_m=row[3],
        plant_overrides=loads_json(row[4], {}),
        notes=row[5],
        created_at=created,
        uuid=_text(row[7]),
        affected_side=row[8] or "",
        diagnosis=row[9] or "",
    )


def _text(value: Any) -> str | None:
    return None if value is None else str(value)


def session_from_row(row: tuple[Any, ...]) -> SessionInfo:
    started = from_db_time(row[10])
    assert started is not None
    return SessionInfo(
        id=row[0],
        subject_id=row[1],
        subject_code=row[2],
        status=SessionStatus(row[3]),
        reason=row[4],
        controller=row[5],
        trajectory_kind=row[6],
        backend=row[7],
        software_version=row[8],
        period_s=row[9],
        started_at=started,
        ended_at=from_db_time(row[11]),
        duration_s=row[12],
        summary=SessionSummary(row[13], row[14], row[15], row[16], row[17] or 0.0, row[18] or 0.0, row[19] or 0.0),
        timing=loads_json(row[20], {}),
        config=loads_json(row[21], {}),
        uuid=_text(row[22]),
        device_id=_text(row[23]),
    )


def event_kind(text: str) -> EventKind | str:
    try:
        return EventKind(text)
    except ValueError:
        return text


def page_limit(limit: int) -> int:
    return min(max(1, int(limit)), 1000)


def session_filter(
    subject_id: int | None,
    status: SessionStatus | str | None,
    controller: str | None,
    since: datetime | str | float | None,
    until: datetime | str | float | None,
    device: tuple[str, str] | None = None,
) -> tuple[str, tuple[Any, ...]]:
    """The WHERE clause of a session history filter; ``device``: (its SQL expression, the id)."""
    clauses: list[str] = []
    params: list[Any] = []
    if device is not None:
        clauses.append(f"{device[0]} = ?")
        params.append(device[1])
    if subject_id is not None:
        clauses.append("s.subject_id = ?")
        params.append(int(subject_id))
    if status is not None:
        try:
            params.append(str(SessionStatus(status)))
        except ValueError:
            raise InvalidValueError(f"unknown session status {status!r}") from None
        clauses.append("s.status = ?")
    if controller is not None:
        clauses.append("s.controller = ?")
        params.append(str(controller))
    if since is not None:
        clauses.append("s.started_at >= ?")
        params.append(to_db_time(since))
    if until is not None:
        clauses.append("s.started_at < ?")
        params.append(to_db_time(until))
    where = (" WHERE " + " AND ".join(clauses)) if clauses else ""
    return where, tuple(params)


def full_columns(parts: list[ChunkColumns]) -> dict[str, np.ndarray]:
    columns: dict[str, np.ndarray] = {}
    for name in SAMPLE_FIELDS:
        if name == "tick":
            columns[name] = np.concatenate([p.tick for p in parts]) if parts else np.zeros(0, np.int64)
        elif name == "t_s":
            columns[name] = np.concatenate([p.t_s for p in parts]) if parts else np.zeros(0)
        elif name == "flags":
            flags = [p.flags.astype(np.int64) for p in parts]
            columns[name] = np.concatenate(flags) if parts else np.zeros(0, np.int64)
        else:
            i = ANALOG_FIELDS.index(name)
            values = [p.analog[i].astype(np.float64) for p in parts]
            columns[name] = np.concatenate(values) if parts else np.zeros(0)
    return columns


def take_entries(entries: Entries, order: np.ndarray) -> Entries:
    return Entries(
        entries.tick_first[order],
        entries.tick_last[order],
        entries.t_first_s[order],
        entries.t_last_s[order],
        entries.flags[order],
        entries.order[order],
        entries.vmin[:, order],
        entries.vmax[:, order],
    )
