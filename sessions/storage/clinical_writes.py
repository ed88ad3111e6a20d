"""Writes of the therapist's records: protocols and each session's notes and ratings.

A layer of the store (:class:`~sessions.store.SessionStore` builds on it), over the one
writer connection of :class:`~sessions.storage.database.Database`.
"""

from __future__ import annotations

import math
import re
import sqlite3
import uuid
from typing import Any

from sessions.errors import InvalidValueError, NotFoundError
from sessions.models import Protocol, SessionNotes
from sessions.storage.appending import SampleAppender
from sessions.storage.clinic_schema import record_edits
from sessions.storage.shared_tables import NOTES, PROTOCOLS
from sessions.storage.sql import require
from sessions.storage.values import dumps_json, to_db_time

INITIALS = re.compile(r"^[A-Za-z][A-Za-z.\- ]{0,7}$")
"""A therapist's initials: a letter, then up to 7 letters, dots, hyphens or spaces."""


class _Unset:
    pass


UNSET: Any = _Unset()
"""Marks an argument that was not given (None is a value: "shared", "not rated")."""


def check_name(name: str) -> str:
    text = str(name).strip()
    if not 1 <= len(text) <= 80:
        raise InvalidValueError("a protocol name has 1 to 80 characters")
    return text


def check_settings(settings: object) -> dict[str, Any]:
    """A protocol's settings: a mapping (the body of a session start)."""
    if not isinstance(settings, dict):
        raise InvalidValueError("protocol settings must be a mapping")
    return settings


def protocol_changes(name: str, settings: dict[str, Any], description: str) -> dict[str, Any]:
    """The fields of a protocol a change gives (those not :data:`UNSET`), checked."""
    edits: dict[str, Any] = {}
    if name is not UNSET:
        edits["name"] = check_name(name)
    if settings is not UNSET:
        edits["settings"] = check_settings(settings)
    if description is not UNSET:
        edits["description"] = str(description)
    return edits


def check_rating(name: str, value: float | None, *, integer: bool) -> float | int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not math.isfinite(float(value)) or not 0 <= float(value) <= 10:
        raise InvalidValueError(f"{name} is a number from 0 to 10")
    if integer:
        if float(value) != int(value):
            raise InvalidValueError(f"{name} is a whole number from 0 to 10")
        return int(value)
    return float(value)


def check_initials(text: str) -> str:
    text = str(text).strip()
    if text and not INITIALS.match(text):
        raise InvalidValueError("initials: a letter, then up to 7 letters, dots, hyphens or spaces")
    return text


def _subject_uuid(conn: sqlite3.Connection, subject_id: int | None) -> str | None:
    """The uuid of a patient that exists (None for None). Raises :class:`NotFoundError`."""
    if subject_id is None:
        return None
    require(conn, "subjects", "subject", subject_id)
    return str(conn.execute("SELECT uuid FROM subjects WHERE id = ?", (subject_id,)).fetchone()[0])


def check_notes(note: str, borg_cr10: float | None, pain_nrs: int | None, therapist_initials: str) -> dict[str, Any]:
    """A session's notes checked, by field (the fields of :data:`~sessions.storage.shared_tables.NOTES`).

    Raises:
        InvalidValueError: A rating outside 0-10 (pain: a whole number), bad initials.
    """
    return {
        "note": str(note),
        "borg_cr10": check_rating("borg_cr10", borg_cr10, integer=False),
        "pain_nrs": check_rating("pain_nrs", pain_nrs, integer=True),
        "therapist_initials": check_initials(therapist_initials),
    }


class ClinicalStore(SampleAppender):
    """Protocols and session notes, on top of the recording store.

    Both are shared with the clinic: every write records its edits and queues them in
    its own transaction (:func:`~sessions.storage.clinic_schema.record_edits`).
    """

    # -- protocols -------------------------------------------------------------------

    def create_protocol(
        self, name: str, settings: dict[str, Any], *, subject_id: int | None = None, description: str = ""
    ) -> Protocol:
        """Save an exercise protocol (``subject_id`` None: shared by every patient).

        Raises:
            NotFoundError: ``subject_id`` does not exist.
            InvalidValueError: An empty name or settings that are not a mapping.
        """
        settings = check_settings(settings)
        now, protocol_uuid, name = to_db_time(self.clock()), str(uuid.uuid4()), check_name(name)
        with self._transaction() as conn:
            subject_uuid = _subject_uuid(conn, subject_id)
            cursor = conn.execute(
                "INSERT INTO protocols (name, subject_id, description, settings, created_at, updated_at, uuid)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                (name, subject_id, str(description), dumps_json(settings), now, now, protocol_uuid),
            )
            values: dict[str, object] = {"name": name, "subject_uuid": subject_uuid, "description": str(description)}
            values |= {"settings": settings, "deleted": False}
            record_edits(conn, protocol_uuid, values, self.device_id, now, PROTOCOLS)
        return self.queries.get_protocol(int(cursor.lastrowid or 0))

    def update_protocol(
        self,
        protocol_id: int,
        *,
        name: str = UNSET,
        settings: dict[str, Any] = UNSET,
        subject_id: int | None = UNSET,
        description: str = UNSET,
    ) -> Protocol:
        """Change some fields of a protocol. Sessions started from it keep the settings they ran with.

        Raises:
            NotFoundError: No such protocol, or no such ``subject_id``.
            InvalidValueError: An empty name or settings that are not a mapping.
        """
        edits = protocol_changes(name, settings, description)
        now = to_db_time(self.clock())
        with self._transaction() as conn:
            require(conn, "protocols", "protocol", protocol_id)
            changes = {k: dumps_json(v) if k == "settings" else v for k, v in edits.items()}
            if subject_id is not UNSET:
                edits["subject_uuid"] = _subject_uuid(conn, subject_id)
                changes["subject_id"] = subject_id
            changes["updated_at"] = now
            # Column names come from the fixed keys above, values are parameters.
            assignments = ", ".join(f"{column} = ?" for column in changes)
            conn.execute(f"UPDATE protocols SET {assignments} WHERE id = ?", (*changes.values(), protocol_id))
            record_edits(conn, self._protocol_uuid(conn, protocol_id), edits, self.device_id, now, PROTOCOLS)
        return self.queries.get_protocol(protocol_id)

    @staticmethod
    def _protocol_uuid(conn: sqlite3.Connection, protocol_id: int) -> str:
        return str(conn.execute("SELECT uuid FROM protocols WHERE id = ?", (protocol_id,)).fetchone()[0])

    def delete_protocol(self, protocol_id: int) -> None:
        """Delete a protocol (sessions started from it keep their own copy of its settings).

        It leaves every device: the clinic keeps it, marked deleted.

        Raises:
            NotFoundError: No such protocol.
        """
        with self._transaction() as conn:
            require(conn, "protocols", "protocol", protocol_id)
            protocol_uuid = self._protocol_uuid(conn, protocol_id)
            record_edits(conn, protocol_uuid, {"deleted": True}, self.device_id, self.clock(), PROTOCOLS)
            conn.execute("DELETE FROM protocols WHERE id = ?", (protocol_id,))

    # -- notes -------------------------------------------------------------------------

    def save_notes(
        self,
        session_id: int,
        *,
        note: str = "",
        borg_cr10: float | None = None,
        pain_nrs: int | None = None,
        therapist_initials: str = "",
    ) -> SessionNotes:
        """Write (or rewrite) a session's note, ratings and the therapist's initials.

        The fields that changed are recorded as edits for the clinic (the others keep
        the times of their own last edits, so an edit made elsewhere to another field
        is not overwritten by this one).

        Raises:
            NotFoundError: No such session.
            InvalidValueError: A rating outside 0-10 (pain: a whole number), bad initials.
        """
        values = check_notes(note, borg_cr10, pain_nrs, therapist_initials)
        now = to_db_time(self.clock())
        with self._transaction() as conn:
            row = conn.execute("SELECT uuid FROM sessions WHERE id = ?", (session_id,)).fetchone()
            if row is None:
                raise NotFoundError("session", session_id)
            before = conn.execute(
                "SELECT note, borg_cr10, pain_nrs, therapist_initials FROM session_notes WHERE session_id = ?",
                (session_id,),
            ).fetchone()
            current = dict(zip(values, before or ("", None, None, ""), strict=True))
            conn.execute(
                "INSERT INTO session_notes (session_id, note, borg_cr10, pain_nrs, therapist_initials, updated_at)"
                " VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT (session_id) DO UPDATE SET note = excluded.note,"
                " borg_cr10 = excluded.borg_cr10, pain_nrs = excluded.pain_nrs,"
                " therapist_initials = excluded.therapist_initials, updated_at = excluded.updated_at",
                (session_id, *values.values(), now),
            )
            changed = {k: v for k, v in values.items() if v != current[k]}
            if changed:
                record_edits(conn, str(row[0]), changed, self.device_id, now, NOTES)
        return self.queries.get_notes(session_id)
