"""The device side of the clinic database: identity, outbox and patient edit history (SQLite).

- ``device_identity``: this database's device id (a UUID made once, at the migration).
- ``subjects.uuid`` / ``sessions.uuid``: a global id besides the local integer id, so
  records from different devices never collide in the clinic database.
- ``subjects.field_times``: per field, the time of the edit that set it (the merge rule
  is "last edit per field wins").
- ``subject_edits``: every edit of a patient record, made here or pulled from the
  clinic (the earlier values stay there).
- ``outbox``: what is still to be sent to the clinic database, one row per item
  (``kind``, ``ref``); a row goes when the clinic has it.
- ``sync_state``: named values of the replication (the pull cursor...).

Existing rows get their UUIDs here, and every finished session and every subject is
queued, so a device that joins a clinic later sends its whole history.
"""

from __future__ import annotations

import json
import sqlite3
import uuid
from datetime import datetime

from sessions.storage.edit_clock import local_stamps
from sessions.storage.lww import LwwTable
from sessions.storage.shared_tables import SUBJECT_FIELDS, SUBJECTS
from sessions.storage.values import dumps_json, from_db_time, to_db_time, utc_now

__all__ = ["SUBJECT_FIELDS", "apply_identity_outbox", "device_id_of", "queue_item", "record_edits"]

_SCRIPT = """
CREATE TABLE device_identity (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    device_id TEXT NOT NULL,
    created_at TEXT NOT NULL
);
ALTER TABLE subjects ADD COLUMN uuid TEXT;
ALTER TABLE subjects ADD COLUMN field_times TEXT NOT NULL DEFAULT '{}';
ALTER TABLE sessions ADD COLUMN uuid TEXT;
CREATE TABLE subject_edits (
    id INTEGER PRIMARY KEY,
    edit_uuid TEXT NOT NULL UNIQUE,
    subject_uuid TEXT NOT NULL,
    field TEXT NOT NULL,
    value TEXT NOT NULL,
    edited_at TEXT NOT NULL,
    device_id TEXT NOT NULL
);
CREATE INDEX subject_edits_by_subject ON subject_edits (subject_uuid, field, edited_at);
CREATE TABLE outbox (
    id INTEGER PRIMARY KEY,
    kind TEXT NOT NULL,
    ref TEXT NOT NULL,
    queued_at TEXT NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    last_error TEXT NOT NULL DEFAULT '',
    UNIQUE (kind, ref)
);
CREATE TABLE sync_state (
    name TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
"""


def _statements(script: str) -> list[str]:
    return [s for s in script.split(";") if s.strip()]


def apply_identity_outbox(conn: sqlite3.Connection) -> None:
    """The migration: create the tables and columns, give existing rows UUIDs, queue them."""
    for statement in _statements(_SCRIPT):
        conn.execute(statement)
    now = to_db_time(utc_now())
    device_id = str(uuid.uuid4())
    conn.execute("INSERT INTO device_identity (id, device_id, created_at) VALUES (1, ?, ?)", (device_id, now))
    for table in ("subjects", "sessions"):
        ids = [r[0] for r in conn.execute(f"SELECT id FROM {table}")]
        conn.executemany(f"UPDATE {table} SET uuid = ? WHERE id = ?", [(str(uuid.uuid4()), i) for i in ids])
        conn.execute(f"CREATE UNIQUE INDEX {table}_by_uuid ON {table} (uuid)")
    subjects = conn.execute(
        "SELECT uuid, code, body_mass_kg, height_m, plant_overrides, notes, created_at, affected_side, diagnosis"
        " FROM subjects"
    ).fetchall()
    for subject_uuid, code, mass, height, overrides, notes, created_at, side, diagnosis in subjects:
        values = {"code": code, "body_mass_kg": mass, "height_m": height, "notes": notes}
        values |= {"affected_side": side, "diagnosis": diagnosis}
        values["plant_overrides"] = _json_value(overrides)
        record_edits(conn, subject_uuid, values, device_id, created_at)
    conn.execute(
        "INSERT INTO outbox (kind, ref, queued_at) SELECT 'session', uuid, ? FROM sessions WHERE status != 'running'",
        (now,),
    )
    if conn.execute("SELECT 1 FROM device_profile").fetchone() is not None:
        queue_item(conn, "device_profile", "profile")


def _json_value(text: str | None) -> object:
    return json.loads(text) if text else {}


def record_edits(
    conn: sqlite3.Connection,
    record_uuid: str,
    values: dict[str, object],
    device_id: str,
    edited_at: str | datetime,
    spec: LwwTable = SUBJECTS,
) -> None:
    """Record edits of a shared record made here, set their field times, queue them for the clinic.

    Args:
        conn: The writer's connection, inside the transaction of the write itself.
        record_uuid: The record's global id.
        values: The fields changed, by name, as plain JSON values.
        device_id: This device.
        edited_at: The time of the edit by this device's clock; each field's edit is
            stamped from it by :func:`~sessions.storage.edit_clock.local_stamps`
            (corrected to the clinic's clock, after the latest edit of the field seen).
        spec: The shared table (patients unless given).
    """
    wall = from_db_time(to_db_time(edited_at))
    assert wall is not None
    stamps = local_stamps(conn, spec.table, spec.local_match, record_uuid, list(values), wall)
    rows = [(str(uuid.uuid4()), record_uuid, f, dumps_json(v), stamps[f], device_id) for f, v in values.items()]
    conn.executemany(
        f"INSERT INTO {spec.local_edits} (edit_uuid, {spec.record_column}, field, value, edited_at, device_id)"
        " VALUES (?, ?, ?, ?, ?, ?)",
        rows,
    )
    times = {field: [stamps[field], device_id] for field in values}
    conn.execute(
        f"UPDATE {spec.table} SET field_times = json_patch(field_times, ?) WHERE {spec.local_match}",
        (dumps_json(times), record_uuid),
    )
    conn.executemany(
        "INSERT INTO outbox (kind, ref, queued_at) VALUES (?, ?, ?) ON CONFLICT DO NOTHING",
        [(spec.kind, row[0], to_db_time(wall)) for row in rows],
    )


def queue_item(conn: sqlite3.Connection, kind: str, ref: str) -> None:
    """Queue one item for the clinic database (nothing when it is queued already)."""
    conn.execute(
        "INSERT INTO outbox (kind, ref, queued_at) VALUES (?, ?, ?) ON CONFLICT DO NOTHING",
        (kind, ref, to_db_time(utc_now())),
    )


def device_id_of(conn: sqlite3.Connection) -> str:
    """This database's device id."""
    return str(conn.execute("SELECT device_id FROM device_identity WHERE id = 1").fetchone()[0])
