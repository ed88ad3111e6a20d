"""Records edited on several devices, merged field by field: the last edit of each field wins.

An edit is ``(edit_uuid, record_uuid, field, value, edited_at, device_id)``. Every edit
ever received is kept in the clinic's history table (``subject_history`` for patients),
winners and losers alike, so no edit is lost; the record holds, per field, the value of
the latest edit (``edited_at``, then the device id on a tie) and that edit's time in
``field_times``. Applying the same edit twice, or edits in any order, gives the same
record: uploads may repeat.

A *unique field* (a patient's code) that a new record or an edit gives a value another
live record has is not merged: the record is marked ``conflict_with`` that one (it leaves
the unique index) until a person resolves it (:func:`resolve_conflict`: merge it into the
other, or rename it). A later edit to a free value also resolves it.

A :class:`LwwTable` declares such a table; the functions here work for any of them.
"""

from __future__ import annotations

import json
import uuid
from dataclasses import dataclass
from typing import Any

from sessions.errors import DuplicateSubjectError, NotFoundError
from sessions.storage.edit_clock import clinic_stamps
from sessions.storage.values import to_db_time

UNIQUE_VALUE_LOCK = 0x4C57
"""The first key of the advisory locks on unique values (the second: the value's hash)."""


@dataclass(frozen=True, slots=True)
class LwwTable:
    """A table merged field by field.

    Attributes:
        table: The table, same name on the device and in the clinic.
        history: The clinic's table of every edit.
        local_edits: The device's table of its edits (its outbox refers to them).
        fields: The merged fields.
        json_fields: Those stored as JSON.
        unique: The field whose value must be unique among live records (case-insensitive).
        record_column: The column of both edit tables naming the record's uuid.
        revision_sequence: The clinic's sequence that numbers the table's changes (the pull cursor).
        kind: The outbox kind of its edits on the device.
        local_match: The device's condition selecting the record of a uuid (one ``?``).
    """

    table: str
    history: str
    local_edits: str
    fields: tuple[str, ...]
    json_fields: tuple[str, ...] = ()
    unique: str | None = None
    record_column: str = "subject_uuid"
    revision_sequence: str = "subject_revision"
    kind: str = "subject_edit"
    local_match: str = "uuid = ?"


@dataclass(frozen=True, slots=True)
class Edit:
    """One edit of one field."""

    edit_uuid: str
    record_uuid: str
    field: str
    value: Any
    edited_at: str
    device_id: str

    @property
    def stamp(self) -> tuple[str, str]:
        """What orders edits of a field: time, then device."""
        return (to_db_time(self.edited_at), self.device_id)


def _live(conn: Any, spec: LwwTable, record_uuid: str) -> tuple[Any, ...] | None:
    """The record a uuid names now (following ``merged_into``), locked for update."""
    for _ in range(16):
        row = conn.execute(
            f"SELECT uuid::text, merged_into::text, field_times, conflict_with::text FROM {spec.table}"
            " WHERE uuid = %s FOR UPDATE",
            (record_uuid,),
        ).fetchone()
        if row is None or row[1] is None:
            return None if row is None else tuple(row)
        record_uuid = row[1]
    raise NotFoundError(spec.table, record_uuid)


def _taken_by(conn: Any, spec: LwwTable, value: str, record_uuid: str) -> str | None:
    row = conn.execute(
        f"SELECT uuid::text FROM {spec.table} WHERE lower({spec.unique}) = lower(%s) AND uuid != %s"
        " AND conflict_with IS NULL AND merged_into IS NULL",
        (value, record_uuid),
    ).fetchone()
    return None if row is None else str(row[0])


def _column_value(spec: LwwTable, field: str, value: Any) -> Any:
    return json.dumps(value) if field in spec.json_fields else value


def push_edits(conn: Any, spec: LwwTable, edits: list[Edit], *, strict_unique: bool = False) -> list[str]:
    """Store and merge edits (one transaction of the caller); the uuids of records now in conflict.

    Args:
        conn: A psycopg connection inside a transaction.
        spec: The table.
        edits: Edits of any records, in any order; those already stored are skipped.
        strict_unique: Refuse a taken unique value (:class:`DuplicateSubjectError`) rather
            than mark a conflict: for edits made online, at the station.
    """
    if spec.unique is not None:
        # A unique value given by two writers at once: the second waits for the first to
        # commit, then sees its record and marks the conflict (instead of a unique
        # violation). Values are locked first and in one order, records after them.
        for value in sorted({str(e.value).lower() for e in edits if e.field == spec.unique}):
            conn.execute("SELECT pg_advisory_xact_lock(%s, hashtext(%s))", (UNIQUE_VALUE_LOCK, f"{spec.table}:{value}"))
    by_record: dict[str, list[Edit]] = {}
    for edit in edits:
        inserted = conn.execute(
            f"INSERT INTO {spec.history} (edit_uuid, {spec.record_column}, field, value, edited_at, device_id)"
            " VALUES (%s, %s, %s, %s, %s, %s) ON CONFLICT (edit_uuid) DO NOTHING RETURNING edit_uuid",
            (edit.edit_uuid, edit.record_uuid, edit.field, json.dumps(edit.value), edit.edited_at, edit.device_id),
        ).fetchone()
        if inserted is not None:
            by_record.setdefault(edit.record_uuid, []).append(edit)
    conflicts = []
    # Records are locked in one order (their uuids) by every writer: two devices sending
    # edits of the same patients at once would otherwise deadlock.
    for record_uuid, new in sorted(by_record.items()):
        if _merge_record(conn, spec, record_uuid, sorted(new, key=lambda e: e.stamp), strict_unique):
            conflicts.append(record_uuid)
    return conflicts


def _merge_record(conn: Any, spec: LwwTable, record_uuid: str, edits: list[Edit], strict: bool) -> bool:
    row = _live(conn, spec, record_uuid)
    if row is None:
        _create(conn, spec, record_uuid, edits)
        row = _live(conn, spec, record_uuid)
        assert row is not None
    target, _, times, conflict_with = row
    times = dict(times or {})
    changes: dict[str, Any] = {}
    for edit in edits:
        current = times.get(edit.field)
        if current is None or edit.stamp > tuple(current):
            times[edit.field] = list(edit.stamp)
            changes[edit.field] = edit.value
    if spec.unique is not None and spec.unique in changes:
        other = _taken_by(conn, spec, str(changes[spec.unique]), target)
        if other is not None and strict:
            raise DuplicateSubjectError(str(changes[spec.unique]))
        conflict_with = other
    assignments = "".join(f", {f} = %s" for f in changes)
    conn.execute(
        f"UPDATE {spec.table} SET field_times = %s, conflict_with = %s, revision = nextval('{spec.revision_sequence}')"
        f"{assignments} WHERE uuid = %s",
        (json.dumps(times), conflict_with, *(_column_value(spec, f, v) for f, v in changes.items()), target),
    )
    if spec.unique is not None and spec.unique in changes:
        recheck_conflicts_with(conn, spec, target)  # it left its old value: who waited for it?
    return conflict_with is not None


def recheck_conflicts_with(conn: Any, spec: LwwTable, record_uuid: str) -> None:
    """Records in conflict with one that gave up its unique value (renamed, merged away): checked again.

    Each takes its value when it is free now (its conflict ends), or is in conflict with
    the record that holds it; either way it gets a new revision, so devices pull it.
    """
    assert spec.unique is not None
    rows = conn.execute(
        f"SELECT uuid::text, {spec.unique} FROM {spec.table} WHERE conflict_with = %s AND merged_into IS NULL"
        " AND uuid != %s ORDER BY uuid FOR UPDATE",
        (record_uuid, record_uuid),
    ).fetchall()
    for waiting, value in rows:
        other = _taken_by(conn, spec, str(value), waiting)
        conn.execute(
            f"UPDATE {spec.table} SET conflict_with = %s, revision = nextval('{spec.revision_sequence}')"
            " WHERE uuid = %s",
            (other, waiting),
        )


def _create(conn: Any, spec: LwwTable, record_uuid: str, edits: list[Edit]) -> None:
    """A record first seen: created from its edits, in conflict when its unique value is taken.

    A table without a unique field takes any record (its fields keep their defaults
    until an edit sets them).
    """
    latest: dict[str, Edit] = {}
    for edit in edits:
        latest[edit.field] = edit
    if spec.unique is not None and spec.unique not in latest:
        raise NotFoundError(f"{spec.table} record (no {spec.unique} among its edits)", record_uuid)
    first = min(edits, key=lambda e: e.stamp)
    # Out of the unique index (in conflict with itself) until its edits are merged just after.
    columns = [spec.unique] if spec.unique else []
    values: list[Any] = [f"(new {record_uuid})"] if spec.unique else []
    conn.execute(
        f"INSERT INTO {spec.table} (uuid, created_at, origin_device, field_times, conflict_with"
        f"{''.join(', ' + c for c in columns)}) VALUES (%s, %s, %s, '{{}}', %s{', %s' * len(columns)})",
        (record_uuid, first.edited_at, first.device_id, record_uuid if spec.unique else None, *values),
    )


def pull_changes(conn: Any, spec: LwwTable, after_revision: int, limit: int = 500) -> list[dict[str, Any]]:
    """Records changed after ``after_revision``, in revision order, as plain values."""
    names = ", ".join(spec.fields)
    rows = conn.execute(
        f"SELECT uuid::text, {names}, created_at, field_times, revision, conflict_with::text, merged_into::text"
        f" FROM {spec.table} WHERE revision > %s ORDER BY revision LIMIT %s",
        (after_revision, limit),
    ).fetchall()
    out = []
    for row in rows:
        values = dict(zip(spec.fields, row[1 : 1 + len(spec.fields)], strict=True))
        rest = row[1 + len(spec.fields) :]
        out.append(
            {
                "uuid": row[0],
                "values": values,
                "created_at": to_db_time(rest[0]),
                "field_times": dict(rest[1] or {}),
                "revision": int(rest[2]),
                "conflict_with": rest[3],
                "merged_into": rest[4],
            }
        )
    return out


def list_conflicts(conn: Any, spec: LwwTable) -> list[dict[str, Any]]:
    """Records waiting for a person: each with the record whose unique value it shares."""
    assert spec.unique is not None
    u = spec.unique
    rows = conn.execute(
        f"SELECT a.uuid::text, a.{u}, a.origin_device::text, a.created_at, b.uuid::text, b.{u},"
        f" b.origin_device::text, b.created_at FROM {spec.table} AS a JOIN {spec.table} AS b"
        " ON b.uuid = a.conflict_with WHERE a.merged_into IS NULL ORDER BY a.created_at, a.uuid"
    ).fetchall()
    return [
        {
            "uuid": r[0],
            u: r[1],
            "origin_device": r[2],
            "created_at": r[3].isoformat(),
            "other": {"uuid": r[4], u: r[5], "origin_device": r[6], "created_at": r[7].isoformat()},
        }
        for r in rows
    ]


def resolve_conflict(
    conn: Any, spec: LwwTable, record_uuid: str, action: str, *, new_value: str | None = None, by: str = "station"
) -> dict[str, Any]:
    """Resolve a conflict: ``merge`` the record into the other, or ``rename`` it to ``new_value``.

    A merge moves its sessions, identifications and model versions to the other record
    and leaves it as an alias
    (``merged_into``), so later uploads naming it land on the other one. A rename is
    recorded as an edit of ``by``.

    Raises:
        NotFoundError: No such record in conflict.
        DuplicateSubjectError: ``new_value`` is taken too.
    """
    row = conn.execute(
        f"SELECT id, conflict_with::text FROM {spec.table} WHERE uuid = %s AND merged_into IS NULL FOR UPDATE",
        (record_uuid,),
    ).fetchone()
    if row is None or row[1] is None:
        raise NotFoundError(f"conflict of {spec.table}", record_uuid)
    record_id, other_uuid = row
    if action == "merge":
        kept = _live(conn, spec, other_uuid)  # the live record, should the other be an alias itself
        if kept is None:
            raise NotFoundError(spec.table, other_uuid)
        other_uuid = kept[0]
        other_id = conn.execute(f"SELECT id FROM {spec.table} WHERE uuid = %s", (other_uuid,)).fetchone()[0]
        for table in ("sessions", "identifications", "subject_models"):  # the patient's record follows it
            conn.execute(f"UPDATE {table} SET subject_id = %s WHERE subject_id = %s", (other_id, record_id))
        conn.execute(
            f"UPDATE {spec.table} SET merged_into = %s, conflict_with = NULL,"
            f" revision = nextval('{spec.revision_sequence}') WHERE id = %s",
            (other_uuid, record_id),
        )
        recheck_conflicts_with(conn, spec, record_uuid)
        return {"uuid": record_uuid, "action": "merge", "merged_into": other_uuid}
    assert spec.unique is not None and new_value is not None
    stamp = clinic_stamps(conn, spec.table, record_uuid, [spec.unique])[spec.unique]
    edit = Edit(str(uuid.uuid4()), record_uuid, spec.unique, new_value, stamp, by)
    push_edits(conn, spec, [edit], strict_unique=True)
    return {"uuid": record_uuid, "action": "rename", spec.unique: new_value}
