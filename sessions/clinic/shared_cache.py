"""The device's copy of the clinic's protocols and session notes, and the merge of any pulled page.

As for patients (:mod:`sessions.clinic.cache`): a pulled record is merged field by
field with the local one (the later edit of a field wins), without queueing anything.

- A protocol is found by its uuid; it names its patient by the patient's uuid, which
  becomes the local patient's id. A protocol whose patient is not here (yet) is
  deferred; a protocol marked deleted leaves the device.
- A session's notes are found by the session's uuid: only the device that recorded the
  session has it, the others skip the record.
"""

from __future__ import annotations

import json
import sqlite3
from typing import Any

from sessions.clinic.cache import Apply, apply_records, apply_subjects, newer_fields
from sessions.storage.lww import LwwTable
from sessions.storage.shared_tables import NOTES, PROTOCOLS, SUBJECTS
from sessions.storage.values import dumps_json


def _updated_at(times: dict[str, Any]) -> str:
    return max(str(t[0]) for t in times.values())


def _set_fields(
    conn: sqlite3.Connection, table: str, where: str, key: Any, stored: dict[str, Any], times: dict[str, Any]
) -> None:
    # Column names come from the fixed field lists, values are parameters.
    assignments = "".join(f", {f} = ?" for f in stored)
    conn.execute(
        f"UPDATE {table} SET field_times = ?, updated_at = ?{assignments} WHERE {where}",
        (dumps_json(times), _updated_at(times), *stored.values(), key),
    )


def apply_note(conn: sqlite3.Connection, record: dict[str, Any]) -> bool:
    """Merge a session's pulled notes (skipped when the session is not on this device)."""
    session = conn.execute("SELECT id FROM sessions WHERE uuid = ?", (record["uuid"],)).fetchone()
    if session is None:
        return True
    values, remote_times = record["values"], record["field_times"]
    row = conn.execute("SELECT field_times FROM session_notes WHERE session_id = ?", (session[0],)).fetchone()
    if row is None:
        conn.execute(
            "INSERT INTO session_notes (session_id, updated_at, field_times) VALUES (?, ?, '{}')",
            (session[0], record["created_at"]),
        )
    local_times = json.loads(row[0] or "{}") if row is not None else {}
    newer = newer_fields(values, remote_times, local_times)
    if newer:
        stored = {f: "" if v is None and f in ("note", "therapist_initials") else v for f, v in newer.items()}
        times = {**local_times, **{f: remote_times[f] for f in newer}}
        _set_fields(conn, "session_notes", "session_id = ?", session[0], stored, times)
    return True


def _deleted_here(conn: sqlite3.Connection, protocol_uuid: str) -> bool:
    """True when this device deleted the protocol (its edit may not have reached the clinic yet)."""
    found = conn.execute(
        f"SELECT 1 FROM {PROTOCOLS.local_edits} WHERE record_uuid = ? AND field = 'deleted' AND value = 'true'",
        (protocol_uuid,),
    ).fetchone()
    return found is not None


def apply_protocol(conn: sqlite3.Connection, record: dict[str, Any]) -> bool:
    """Merge a pulled protocol; False (deferred) when the patient it names is not here."""
    values, remote_times = record["values"], record["field_times"]
    row = conn.execute("SELECT id, field_times FROM protocols WHERE uuid = ?", (record["uuid"],)).fetchone()
    if values.get("deleted") or (row is None and _deleted_here(conn, record["uuid"])):
        if row is not None:
            conn.execute("DELETE FROM protocols WHERE id = ?", (row[0],))
        return True
    subject_id = None
    if values.get("subject_uuid") is not None:
        subject = conn.execute("SELECT id FROM subjects WHERE uuid = ?", (values["subject_uuid"],)).fetchone()
        if subject is None:
            return False
        subject_id = subject[0]
    if row is None:
        conn.execute(
            "INSERT INTO protocols (uuid, name, subject_id, description, settings, created_at, updated_at,"
            " field_times) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (
                record["uuid"],
                values["name"],
                subject_id,
                values["description"] or "",
                dumps_json(values["settings"] or {}),
                record["created_at"],
                _updated_at(remote_times),
                dumps_json(remote_times),
            ),
        )
        return True
    local_times = json.loads(row[1] or "{}")
    newer = newer_fields(values, remote_times, local_times)
    newer.pop("deleted", None)
    if newer:
        stored = {f: dumps_json(v or {}) if f == "settings" else v for f, v in newer.items()}
        if "subject_uuid" in stored:
            del stored["subject_uuid"]
            stored["subject_id"] = subject_id
        times = {**local_times, **{f: remote_times[f] for f in newer}}
        _set_fields(conn, "protocols", "id = ?", row[0], stored, times)
    return True


_APPLY: dict[str, Apply] = {PROTOCOLS.table: apply_protocol, NOTES.table: apply_note}


def apply_pulled(conn: sqlite3.Connection, spec: LwwTable, records: list[dict[str, Any]]) -> tuple[int, int]:
    """Merge a pulled page of a shared table; the new cursor and the number deferred."""
    if spec.table == SUBJECTS.table:
        return apply_subjects(conn, records)
    return apply_records(conn, records, _APPLY[spec.table])
