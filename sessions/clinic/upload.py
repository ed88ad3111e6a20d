"""Sending one finished session (row, chunks, overview, events, measures) and the device's profile to the clinic.

A session goes in one PostgreSQL transaction: ``INSERT ... ON CONFLICT (uuid) DO
NOTHING`` of its row, then ``COPY`` of its chunk rows (the device's compressed layout,
as ``bytea``), overview rows and events, and its progress measures as the device
stored them when it closed the session. Either all of it is committed or none, and a
second upload of the same session (after a crash between the commit and the outbox
update, or a retry) finds its uuid and adds nothing: at least once, never twice.
"""

from __future__ import annotations

import sqlite3
from typing import Any

from sessions.errors import StoreError
from sessions.storage.metrics import METRIC_COLUMNS

_SESSION_COLUMNS = (
    "id, subject_id, config, controller, trajectory_kind, backend, software_version, period_s, status,"
    " reason, started_at, ended_at, duration_s, n_samples, rmse_rad, max_abs_error_rad, max_abs_torque_nm,"
    " kp_limit_s, ki_limit_s, kd_limit_s, timing"
)
_CHUNK_COLUMNS = (
    "chunk_index, first_tick, n, t0_s, t1_s, layout, err_n, err_sq_sum_rad2, max_abs_err_rad,"
    " max_abs_tau_nm, n_kp_limit, n_ki_limit, n_kd_limit, data"
)
_PAGE = 128


class SubjectNotInClinicError(StoreError):
    """A session's subject has not reached the clinic database yet (its edits go first)."""


def register_device(pg: Any, device_id: str, software_version: str) -> None:
    """Record the device's contact (first time: its row)."""
    pg.execute(
        "INSERT INTO devices (device_id, software_version) VALUES (%s, %s) ON CONFLICT (device_id)"
        " DO UPDATE SET last_seen = now(), software_version = excluded.software_version",
        (device_id, software_version),
    )


def clinic_subject_id(pg: Any, subject_uuid: str) -> int:
    """The clinic's id of a subject, following merges.

    Raises:
        SubjectNotInClinicError: It is not there.
    """
    for _ in range(16):
        row = pg.execute("SELECT id, merged_into::text FROM subjects WHERE uuid = %s", (subject_uuid,)).fetchone()
        if row is None:
            raise SubjectNotInClinicError(f"subject {subject_uuid} is not in the clinic database yet")
        if row[1] is None:
            return int(row[0])
        subject_uuid = row[1]
    raise SubjectNotInClinicError(f"subject {subject_uuid}: merge chain too long")


def upload_session(pg: Any, local: sqlite3.Connection, device_id: str, session_uuid: str) -> bool:
    """Send one session in one transaction; False when the clinic had it already (or it is gone here).

    Args:
        pg: psycopg connection (not in a transaction).
        local: Read-only connection to the device's SQLite file.
        device_id: This device.
        session_uuid: The session.
    """
    row = local.execute(f"SELECT {_SESSION_COLUMNS}, uuid FROM sessions WHERE uuid = ?", (session_uuid,)).fetchone()
    if row is None:
        return False  # deleted on the device before it was sent
    local_id, subject_id = row[0], row[1]
    subject_uuid = None
    if subject_id is not None:
        subject_uuid = local.execute("SELECT uuid FROM subjects WHERE id = ?", (subject_id,)).fetchone()[0]
    with pg.transaction():
        clinic_subject = None if subject_uuid is None else clinic_subject_id(pg, subject_uuid)
        inserted = pg.execute(
            "INSERT INTO sessions (uuid, device_id, local_id, subject_id, config, controller, trajectory_kind,"
            " backend, software_version, period_s, status, reason, started_at, ended_at, duration_s, n_samples,"
            " rmse_rad, max_abs_error_rad, max_abs_torque_nm, kp_limit_s, ki_limit_s, kd_limit_s, timing)"
            " VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s)"
            " ON CONFLICT (uuid) DO NOTHING RETURNING id",
            (session_uuid, device_id, local_id, clinic_subject, *row[2:21]),
        ).fetchone()
        if inserted is None:
            return False
        _copy_children(pg, local, local_id, int(inserted[0]))
    return True


def _pages(local: sqlite3.Connection, sql: str, session_id: int) -> Any:
    after = -1
    while True:
        rows = local.execute(sql, (session_id, after, _PAGE)).fetchall()
        yield from rows
        if len(rows) < _PAGE:
            return
        after = rows[-1][0]


def _copy_children(pg: Any, local: sqlite3.Connection, local_id: int, clinic_id: int) -> None:
    cursor = pg.cursor()
    with cursor.copy(f"COPY samples (session_id, {_CHUNK_COLUMNS}) FROM STDIN") as copy:
        sql = (
            f"SELECT {_CHUNK_COLUMNS} FROM samples WHERE session_id = ? AND chunk_index > ?"
            " ORDER BY chunk_index LIMIT ?"
        )
        for chunk in _pages(local, sql, local_id):
            copy.write_row((clinic_id, *chunk))
    with cursor.copy("COPY sample_overview (session_id, chunk_index, step_ticks, n_entries, data) FROM STDIN") as copy:
        sql = (
            "SELECT chunk_index, step_ticks, n_entries, data FROM sample_overview WHERE session_id = ?"
            " AND chunk_index > ? ORDER BY chunk_index LIMIT ?"
        )
        for entry in _pages(local, sql, local_id):
            copy.write_row((clinic_id, *entry))
    with cursor.copy("COPY events (session_id, tick, t_s, kind, reason, data, wall_time_s) FROM STDIN") as copy:
        sql = (
            "SELECT id, tick, t_s, kind, reason, data, wall_time_s FROM events WHERE session_id = ? AND id > ?"
            " ORDER BY id LIMIT ?"
        )
        for event in _pages(local, sql, local_id):
            copy.write_row((clinic_id, *event[1:]))
    metrics = local.execute(
        f"SELECT {METRIC_COLUMNS} FROM session_metrics WHERE session_id = ?", (local_id,)
    ).fetchone()
    if metrics is not None:  # a session closed before the device had the table has none: the station computes them
        pg.execute(
            f"INSERT INTO session_metrics (session_id, {METRIC_COLUMNS}) VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s)",
            (clinic_id, *metrics),
        )


def upload_device_profile(pg: Any, local: sqlite3.Connection, device_id: str) -> bool:
    """Send the device's profile; the clinic keeps the newest (False when it had that or a newer one)."""
    row = local.execute(
        "SELECT motor_model, firmware, motor_id, angle_offset_rad, direction, torque_scale, zeroed_at, updated_at"
        " FROM device_profile WHERE id = 1"
    ).fetchone()
    if row is None:
        return False
    with pg.transaction():
        done = pg.execute(
            "INSERT INTO device_profiles (device_id, motor_model, firmware, motor_id, angle_offset_rad, direction,"
            " torque_scale, zeroed_at, updated_at) VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s)"
            " ON CONFLICT (device_id) DO UPDATE SET motor_model = excluded.motor_model,"
            " firmware = excluded.firmware, motor_id = excluded.motor_id,"
            " angle_offset_rad = excluded.angle_offset_rad, direction = excluded.direction,"
            " torque_scale = excluded.torque_scale, zeroed_at = excluded.zeroed_at, updated_at = excluded.updated_at"
            " WHERE device_profiles.updated_at < excluded.updated_at RETURNING device_id",
            (device_id, *row),
        ).fetchone()
    return done is not None
