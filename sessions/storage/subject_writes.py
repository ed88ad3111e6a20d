"""Writes of subjects (patients): create, change, delete; each change queued for the clinic."""

from __future__ import annotations

import sqlite3
import uuid
from typing import Any

from sessions.errors import DuplicateSubjectError, StoreError, SubjectHasSessionsError
from sessions.models import Subject
from sessions.plant_models import ANTHROPOMETRIC, entered_provenance
from sessions.storage.checks import check_subject, check_subject_field
from sessions.storage.clinic_schema import record_edits
from sessions.storage.database import Database
from sessions.storage.model_sql import insert_model
from sessions.storage.sql import require
from sessions.storage.values import dumps_json, to_db_time


class _Unset:
    pass


_UNSET: Any = _Unset()


class SubjectWriter(Database):
    """The subjects part of :class:`~sessions.store.SessionStore`."""

    def create_subject(
        self,
        code: str,
        *,
        body_mass_kg: float | None = None,
        height_m: float | None = None,
        plant_overrides: dict[str, Any] | None = None,
        notes: str = "",
        affected_side: str = "",
        diagnosis: str = "",
    ) -> Subject:
        """Add a subject.

        Args:
            code: Pseudonymous code (never a name), unique ignoring case, 1-64 chars.
            body_mass_kg: Body mass, 10-250 kg, optional.
            height_m: Body height, 0.8-2.5 m, optional.
            plant_overrides: Plant parameter overrides (JSON-serialisable mapping).
            notes: Free text (keep identifying details out of it).
            affected_side: ``left``, ``right``, ``both`` or empty.
            diagnosis: Free text (keep identifying details out of it).

        Raises:
            DuplicateSubjectError: The code is taken.
            InvalidValueError: A value is out of its domain.
        """
        fields = check_subject(code, body_mass_kg, height_m, plant_overrides, notes, affected_side, diagnosis)
        created_at, subject_uuid = to_db_time(self.clock()), str(uuid.uuid4())
        overrides_json = dumps_json(fields["plant_overrides"])
        values = (*{**fields, "plant_overrides": overrides_json}.values(), created_at, subject_uuid)
        try:
            with self._transaction() as conn:
                cursor = conn.execute(
                    "INSERT INTO subjects (code, body_mass_kg, height_m, plant_overrides, notes,"
                    " affected_side, diagnosis, created_at, uuid) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    values,
                )
                subject_id = int(cursor.lastrowid or 0)
                insert_model(conn, subject_id, overrides_json, ANTHROPOMETRIC)
                record_edits(conn, subject_uuid, fields, self.device_id, created_at)
        except sqlite3.IntegrityError:
            raise DuplicateSubjectError(values[0]) from None
        return self.queries.get_subject(subject_id)

    def update_subject(
        self,
        subject_id: int,
        *,
        code: str = _UNSET,
        body_mass_kg: float | None = _UNSET,
        height_m: float | None = _UNSET,
        plant_overrides: dict[str, Any] | None = _UNSET,
        notes: str = _UNSET,
        affected_side: str = _UNSET,
        diagnosis: str = _UNSET,
    ) -> Subject:
        """Change some fields of a subject (the others stay); returns the new record.

        New ``plant_overrides`` that differ from the current ones become a new version
        of the subject's model, ``entered by hand`` (the previous versions stay).

        Raises:
            NotFoundError: No such subject.
            DuplicateSubjectError: The new code is taken.
            InvalidValueError: A value is out of its domain.
        """
        given = {
            "code": code,
            "body_mass_kg": body_mass_kg,
            "height_m": height_m,
            "plant_overrides": plant_overrides,
            "notes": notes,
            "affected_side": affected_side,
            "diagnosis": diagnosis,
        }
        changes = {name: check_subject_field(name, v) for name, v in given.items() if v is not _UNSET}
        if "plant_overrides" in changes:
            changes["plant_overrides"] = dumps_json(changes["plant_overrides"])
        try:
            with self._transaction() as conn:
                require(conn, "subjects", "subject", subject_id)
                if "plant_overrides" in changes:
                    row = conn.execute("SELECT plant_overrides FROM subjects WHERE id = ?", (subject_id,)).fetchone()
                    if row[0] != changes["plant_overrides"]:
                        insert_model(conn, subject_id, changes["plant_overrides"], entered_provenance(self.clock()))
                if changes:
                    # Column names come from the fixed keys above, values are parameters.
                    assignments = ", ".join(f"{column} = ?" for column in changes)
                    conn.execute(
                        f"UPDATE subjects SET {assignments} WHERE id = ?",
                        (*changes.values(), subject_id),
                    )
                    edited = {k: (plant_overrides or {}) if k == "plant_overrides" else v for k, v in changes.items()}
                    row = conn.execute("SELECT uuid FROM subjects WHERE id = ?", (subject_id,)).fetchone()
                    record_edits(conn, row[0], edited, self.device_id, self.clock())
        except sqlite3.IntegrityError:
            raise DuplicateSubjectError(str(changes.get("code"))) from None
        return self.queries.get_subject(subject_id)

    def delete_subject(self, subject_id: int, *, cascade: bool = False) -> int:
        """Delete a subject; with ``cascade`` also its sessions, samples and events.

        Returns:
            The number of sessions deleted with it.

        Raises:
            NotFoundError: No such subject.
            SubjectHasSessionsError: It has sessions and ``cascade`` is false.
            StoreError: One of its sessions is being recorded right now.
        """
        with self._transaction() as conn:
            require(conn, "subjects", "subject", subject_id)
            ids = [r[0] for r in conn.execute("SELECT id FROM sessions WHERE subject_id = ?", (subject_id,))]
            if ids and not cascade:
                raise SubjectHasSessionsError(subject_id, len(ids))
            busy = self._recording.intersection(ids)
            if busy:
                raise StoreError(f"session {min(busy)} of subject {subject_id} is being recorded")
            conn.execute("DELETE FROM sessions WHERE subject_id = ?", (subject_id,))
            conn.execute("DELETE FROM subjects WHERE id = ?", (subject_id,))
        self._reclaim_space()
        return len(ids)
