"""The device's copy of the clinic's shared records: pulled records merged into the local SQLite.

Patients are described here; protocols and session notes are merged the same way by
:mod:`sessions.clinic.shared_cache`. :func:`apply_pulled` applies a page of any of them.

A pulled record is merged field by field with the local one (the later edit of each
field wins, by the times in ``field_times``), without queueing anything: it came from
the clinic. A local record whose pending edits are newer keeps them (they go up next).

A pulled record whose code another local record has (the same code created here and
elsewhere while offline) is *deferred*: left as it is until the conflict is resolved in
the clinic, and the pull cursor stays before it so it is fetched again. A record merged
into another in the clinic takes its sessions to the other here too, and its values are
the other's: a merge keeps one record, whichever device created either.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Callable
from typing import Any

from sessions.plant_models import ANTHROPOMETRIC
from sessions.storage.lww import LwwTable
from sessions.storage.model_sql import insert_model
from sessions.storage.shared_tables import STATION_DEVICE
from sessions.storage.values import dumps_json

SUBJECT_CURSOR = "subjects_revision"

Apply = Callable[[sqlite3.Connection, dict[str, Any]], bool]
"""Merge one pulled record into the local copy; False to defer it (it is fetched again)."""


def cursor_name(spec: LwwTable) -> str:
    """The name of a table's pull cursor (``subjects_revision`` for patients)."""
    return f"{spec.table}_revision"


def read_cursor(conn: sqlite3.Connection, name: str) -> int:
    """A named pull cursor (0 before the first pull)."""
    row = conn.execute("SELECT value FROM sync_state WHERE name = ?", (name,)).fetchone()
    return 0 if row is None else int(row[0])


def write_cursor(conn: sqlite3.Connection, name: str, value: int) -> None:
    """Store a pull cursor."""
    conn.execute(
        "INSERT INTO sync_state (name, value) VALUES (?, ?) ON CONFLICT (name) DO UPDATE SET value = excluded.value",
        (name, str(value)),
    )


def apply_subjects(conn: sqlite3.Connection, records: list[dict[str, Any]]) -> tuple[int, int]:
    """Merge pulled subject records (inside the caller's transaction); see :func:`apply_records`."""
    return apply_records(conn, records, _apply)


def apply_records(conn: sqlite3.Connection, records: list[dict[str, Any]], apply: Apply) -> tuple[int, int]:
    """Merge pulled records of one table (inside the caller's transaction).

    A deferred record is tried once more after the others (a rename among them may have
    freed its code, a patient among them may be the one it names).

    Returns:
        The revision up to which every record was applied (the new cursor), and the
        number deferred.
    """
    pending = list(records)
    for _ in range(2):
        pending = [r for r in pending if not apply(conn, r)]
        if not pending:
            break
    cursor = min(r["revision"] for r in pending) - 1 if pending else max(r["revision"] for r in records)
    return cursor, len(pending)


def _apply(conn: sqlite3.Connection, record: dict[str, Any]) -> bool:
    if record["merged_into"] is not None:
        _apply_merge(conn, record["uuid"], record["merged_into"])
        return True
    return _apply_fields(conn, record)


def _apply_merge(conn: sqlite3.Connection, gone: str, into: str) -> None:
    local = conn.execute("SELECT id FROM subjects WHERE uuid = ?", (gone,)).fetchone()
    if local is None:
        return
    target = conn.execute("SELECT id FROM subjects WHERE uuid = ?", (into,)).fetchone()
    if target is None:
        # It becomes the kept record's copy, keeping none of its own values: with no field
        # times, the kept record (deferred, so pulled again in this page) sets every field.
        conn.execute("UPDATE subjects SET uuid = ?, field_times = '{}' WHERE id = ?", (into, local[0]))
        return
    conn.execute("UPDATE sessions SET subject_id = ? WHERE subject_id = ?", (target[0], local[0]))
    conn.execute("UPDATE protocols SET subject_id = ? WHERE subject_id = ?", (target[0], local[0]))
    conn.execute("DELETE FROM subjects WHERE id = ?", (local[0],))


def _apply_fields(conn: sqlite3.Connection, record: dict[str, Any]) -> bool:
    values, remote_times = record["values"], record["field_times"]
    code = str(values["code"])
    clash = conn.execute("SELECT 1 FROM subjects WHERE code = ? AND uuid != ?", (code, record["uuid"])).fetchone()
    row = conn.execute("SELECT id, field_times FROM subjects WHERE uuid = ?", (record["uuid"],)).fetchone()
    if row is None:
        if clash is not None:
            return False
        cursor = conn.execute(
            "INSERT INTO subjects (uuid, code, body_mass_kg, height_m, plant_overrides, notes, created_at,"
            " field_times, affected_side, diagnosis) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                record["uuid"],
                code,
                values["body_mass_kg"],
                values["height_m"],
                dumps_json(values["plant_overrides"] or {}),
                values["notes"] or "",
                record["created_at"],
                dumps_json(remote_times),
                values.get("affected_side") or "",
                values.get("diagnosis") or "",
            ),
        )
        overrides = values["plant_overrides"] or {}
        provenance = pulled_provenance(remote_times["plant_overrides"]) if overrides else ANTHROPOMETRIC
        insert_model(conn, int(cursor.lastrowid or 0), dumps_json(overrides), provenance, sent=False)
        return True
    local_times = json.loads(row[1] or "{}")
    newer = newer_fields(values, remote_times, local_times)
    if "code" in newer and clash is not None:
        return False
    if newer:
        times = {**local_times, **{f: remote_times[f] for f in newer}}
        stored = {f: dumps_json(v or {}) if f == "plant_overrides" else v for f, v in newer.items()}
        assignments = "".join(f", {f} = ?" for f in stored)  # names from the fixed field list
        conn.execute(
            f"UPDATE subjects SET field_times = ?{assignments} WHERE id = ?",
            (dumps_json(times), *stored.values(), row[0]),
        )
        if "plant_overrides" in newer:  # the model changed elsewhere: a version of it here too
            provenance = pulled_provenance(remote_times["plant_overrides"])
            insert_model(conn, row[0], stored["plant_overrides"], provenance, sent=False)
    return True


def pulled_provenance(field_time: list[str] | None) -> str:
    """Provenance of a model version pulled from the clinic: the device that set it, and when."""
    if not field_time:
        return "from the clinic"
    when, device = str(field_time[0])[:10], str(field_time[1])
    where = "the clinic station" if device == STATION_DEVICE else f"device {device[:8]}"
    return f"from the clinic: set on {where} on {when}"


def newer_fields(values: dict[str, Any], remote_times: dict[str, Any], local_times: dict[str, Any]) -> dict[str, Any]:
    """The pulled values whose edits are later than the local copy's of the same field."""
    return {f: v for f, v in values.items() if f in remote_times and _later(remote_times[f], local_times.get(f))}


def _later(remote: list[str] | None, local: list[str] | None) -> bool:
    if remote is None:
        return False
    return local is None or tuple(remote) > tuple(local)
