"""What a device replicates to the clinic database, declared once, and by which merge rule.

Each :class:`Replicated` entry names an outbox kind (what the device's outbox rows say),
the table on both sides, the column of its global id, its merge rule and the function
that sends a batch of items. The uploader walks :data:`REPLICATED` in order (patients
first, so that a session's subject is there before the session).

Merge rules:

- ``ONCE``: written once when finished, never changed afterwards (a session with its
  samples, events and progress measures; a finished identification; a model version);
  a second copy is recognised by its uuid and ignored.
- ``FIELD_LWW``: edited anywhere; merged per field, the last edit wins, every edit kept
  in the clinic's history table, a taken unique value becomes a conflict
  (:mod:`sessions.storage.lww`). Pulled back to every device.
- ``LATEST``: one record per device, the newest replaces the one before (the device's
  profile).
- ``WITHDRAWN``: what went up of a record that never will (the notes of a session
  deleted on its device before its upload) is taken out again, after everything else.

Field-merged tables are patients, protocols and session notes
(:mod:`sessions.storage.shared_tables`). A session's notes are a record of their own,
named by the session's uuid, so they are sent after the sessions but need no session in
the clinic: a note written before its session was uploaded is merged all the same.

To replicate another table: add its columns (``uuid`` at least) in a device migration
and a clinic migration, queue its items in the same transaction as the write that makes
them (``clinic_schema.queue_item`` or ``record_edits``), and add an entry here: for a
field-merged table an :class:`LwwTable` in ``shared_tables`` and ``send=send_lww(spec)``
(and, pulled back, an entry in :data:`PULLED` and its merge in
:mod:`sessions.clinic.cache`); for a write-once row a ``send`` that inserts it with
``ON CONFLICT (uuid) DO NOTHING``, mapping its parent's uuid to the clinic's id as
:func:`sessions.clinic.upload.clinic_subject_id` does.
"""

from __future__ import annotations

import enum
import sqlite3
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sessions.clinic.upload import upload_device_profile, upload_session
from sessions.clinic.upload_models import upload_identification, upload_model
from sessions.storage.lww import Edit, LwwTable, push_edits
from sessions.storage.model_sql import IDENTIFICATION_KIND, MODEL_KIND
from sessions.storage.shared_tables import NOTES, PROTOCOLS, SUBJECTS, WITHDRAWN_KIND
from sessions.storage.values import loads_json

__all__ = ["NOTES", "PROTOCOLS", "PULLED", "REPLICATED", "SUBJECTS", "MergeRule", "Replicated", "send_lww"]


class MergeRule(enum.StrEnum):
    """How copies of a record from several places are combined."""

    ONCE = "once"
    FIELD_LWW = "field-lww"
    LATEST = "latest"
    WITHDRAWN = "withdrawn"


Send = Callable[[Any, sqlite3.Connection, str, list[str]], int]
"""``send(pg, local, device_id, refs)``: send items; returns how many the clinic did not have."""


@dataclass(frozen=True, slots=True)
class Replicated:
    """One replicated kind of record.

    Attributes:
        kind: The outbox kind of its items.
        table: Its table (the same name on the device and in the clinic).
        key: Its global id column.
        rule: Its merge rule.
        send: Sends a batch of items (the caller commits the outbox afterwards).
        batch: Items per call of ``send`` (each call is one clinic transaction or more).
    """

    kind: str
    table: str
    key: str
    rule: MergeRule
    send: Send
    batch: int = 1


def local_edits(local: sqlite3.Connection, spec: LwwTable, refs: list[str]) -> list[Edit]:
    """The device's edits of these edit uuids, in the order they were made."""
    marks = ",".join("?" * len(refs))
    rows = local.execute(
        f"SELECT edit_uuid, {spec.record_column}, field, value, edited_at, device_id FROM {spec.local_edits}"
        f" WHERE edit_uuid IN ({marks}) ORDER BY id",
        refs,
    ).fetchall()
    return [Edit(r[0], r[1], r[2], loads_json(r[3]), r[4], r[5]) for r in rows]


def send_lww(spec: LwwTable) -> Send:
    """The ``send`` of a field-merged table: its edits, merged in one clinic transaction."""

    def send(pg: Any, local: sqlite3.Connection, device_id: str, refs: list[str]) -> int:
        edits = local_edits(local, spec, refs)
        with pg.transaction():
            push_edits(pg, spec, edits)
        return len(edits)

    return send


def _send_sessions(pg: Any, local: sqlite3.Connection, device_id: str, refs: list[str]) -> int:
    return sum(upload_session(pg, local, device_id, ref) for ref in refs)


def _send_identifications(pg: Any, local: sqlite3.Connection, device_id: str, refs: list[str]) -> int:
    return sum(upload_identification(pg, local, device_id, ref) for ref in refs)


def _send_models(pg: Any, local: sqlite3.Connection, device_id: str, refs: list[str]) -> int:
    return sum(upload_model(pg, local, device_id, ref) for ref in refs)


def _send_withdrawals(pg: Any, local: sqlite3.Connection, device_id: str, refs: list[str]) -> int:
    """Notes of sessions deleted on the device before their upload leave the clinic (not a session it has)."""
    done = 0
    with pg.transaction():
        for session_uuid in refs:
            for table, column in ((NOTES.history, NOTES.record_column), (NOTES.table, "uuid")):
                done += pg.execute(
                    f"DELETE FROM {table} WHERE {column} = %s AND NOT EXISTS (SELECT 1 FROM sessions WHERE uuid = %s)",
                    (session_uuid, session_uuid),
                ).rowcount
    return done


def _send_profile(pg: Any, local: sqlite3.Connection, device_id: str, refs: list[str]) -> int:
    return int(upload_device_profile(pg, local, device_id))


REPLICATED: tuple[Replicated, ...] = (
    Replicated(SUBJECTS.kind, "subjects", "uuid", MergeRule.FIELD_LWW, send_lww(SUBJECTS), batch=500),
    Replicated(PROTOCOLS.kind, "protocols", "uuid", MergeRule.FIELD_LWW, send_lww(PROTOCOLS), batch=500),
    Replicated("device_profile", "device_profile", "device_id", MergeRule.LATEST, _send_profile),
    Replicated("session", "sessions", "uuid", MergeRule.ONCE, _send_sessions),
    Replicated(IDENTIFICATION_KIND, "identifications", "uuid", MergeRule.ONCE, _send_identifications),
    Replicated(MODEL_KIND, "subject_models", "uuid", MergeRule.ONCE, _send_models),
    Replicated(NOTES.kind, "session_notes", "uuid", MergeRule.FIELD_LWW, send_lww(NOTES), batch=500),
    Replicated(WITHDRAWN_KIND, "session_notes", "uuid", MergeRule.WITHDRAWN, _send_withdrawals, batch=100),
)
"""Every replicated kind, in upload order."""

PULLED: tuple[LwwTable, ...] = (SUBJECTS, PROTOCOLS, NOTES)
"""Field-merged tables every device pulls back (its offline copy), patients first."""
