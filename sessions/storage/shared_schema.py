"""Device migrations that make session notes and protocols shared records of the clinic.

- ``session_notes.field_times`` and ``session_note_edits``: the notes and ratings of a
  session are merged per field like a patient (:data:`~sessions.storage.shared_tables.NOTES`);
  every edit made here is kept (the clinic keeps every edit of every device).
- ``protocols.uuid``, ``protocols.field_times`` and ``protocol_edits``: a protocol has a
  global id and is merged per field (:data:`~sessions.storage.shared_tables.PROTOCOLS`).

Existing rows are queued as edits made when they were last written, so a device that
had notes or protocols before sends them all.
"""

from __future__ import annotations

import sqlite3
import uuid

from sessions.storage.clinic_schema import device_id_of, record_edits
from sessions.storage.shared_tables import NOTES, PROTOCOLS
from sessions.storage.values import loads_json

_EDITS_TABLE = """
CREATE TABLE {name} (
    id INTEGER PRIMARY KEY,
    edit_uuid TEXT NOT NULL UNIQUE,
    record_uuid TEXT NOT NULL,
    field TEXT NOT NULL,
    value TEXT NOT NULL,
    edited_at TEXT NOT NULL,
    device_id TEXT NOT NULL
)
"""


def _edits_table(conn: sqlite3.Connection, name: str) -> None:
    conn.execute(_EDITS_TABLE.format(name=name))
    conn.execute(f"CREATE INDEX {name}_by_record ON {name} (record_uuid, field, edited_at)")


def apply_shared_notes(conn: sqlite3.Connection) -> None:
    """The migration of session notes: field times, the edits table, existing notes queued."""
    conn.execute("ALTER TABLE session_notes ADD COLUMN field_times TEXT NOT NULL DEFAULT '{}'")
    _edits_table(conn, NOTES.local_edits)
    device_id = device_id_of(conn)
    rows = conn.execute(
        "SELECT s.uuid, n.note, n.borg_cr10, n.pain_nrs, n.therapist_initials, n.updated_at"
        " FROM session_notes AS n JOIN sessions AS s ON s.id = n.session_id"
    ).fetchall()
    for session_uuid, note, borg, pain, initials, updated_at in rows:
        values = {"note": note, "borg_cr10": borg, "pain_nrs": pain, "therapist_initials": initials}
        record_edits(conn, session_uuid, values, device_id, updated_at, NOTES)


def apply_shared_protocols(conn: sqlite3.Connection) -> None:
    """The migration of protocols: a uuid each, field times, the edits table, existing ones queued."""
    conn.execute("ALTER TABLE protocols ADD COLUMN uuid TEXT")
    conn.execute("ALTER TABLE protocols ADD COLUMN field_times TEXT NOT NULL DEFAULT '{}'")
    ids = [r[0] for r in conn.execute("SELECT id FROM protocols")]
    conn.executemany("UPDATE protocols SET uuid = ? WHERE id = ?", [(str(uuid.uuid4()), i) for i in ids])
    conn.execute("CREATE UNIQUE INDEX protocols_by_uuid ON protocols (uuid)")
    _edits_table(conn, PROTOCOLS.local_edits)
    device_id = device_id_of(conn)
    rows = conn.execute(
        "SELECT p.uuid, p.name, s.uuid, p.description, p.settings, p.updated_at"
        " FROM protocols AS p LEFT JOIN subjects AS s ON s.id = p.subject_id"
    ).fetchall()
    for protocol_uuid, name, subject_uuid, description, settings, updated_at in rows:
        values = {"name": name, "subject_uuid": subject_uuid, "description": description}
        values |= {"settings": loads_json(settings, {}), "deleted": False}
        record_edits(conn, protocol_uuid, values, device_id, updated_at, PROTOCOLS)
