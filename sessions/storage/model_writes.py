"""The writer's side of the subject models and the identifications.

:class:`ModelWriter` is a layer of :class:`~sessions.store.SessionStore` (same writer
connection, same transactions). Accepting an identification changes the subject's
overrides and adds the new model version in one transaction, so the subject row and
its history never disagree; the change is an edit of the patient record, so with a
clinic database every device's copy (and its controller) follows.
"""

from __future__ import annotations

import uuid
from typing import Any

from sessions.errors import NotFoundError, StoreError
from sessions.plant_models import IdentificationRecord, IdentificationStatus, SubjectModel
from sessions.storage.checks import check_overrides
from sessions.storage.clinic_schema import queue_item, record_edits
from sessions.storage.database import Database
from sessions.storage.model_sql import (
    IDENTIFICATION_COLUMNS,
    IDENTIFICATION_KIND,
    MODEL_COLUMNS,
    insert_model,
    model_from_row,
)
from sessions.storage.sql import require
from sessions.storage.values import dumps_json, loads_json, to_db_time, utc_now

FAILED_AT_START = "the server ended before the identification finished"


class ModelWriter(Database):
    """Writes of subject models and identifications (see the module docstring)."""

    def start_identification(self, session_id: int, options: dict[str, Any]) -> IdentificationRecord:
        """Record a new identification of ``session_id`` as ``running``.

        Raises:
            NotFoundError: No such session.
        """
        with self._transaction() as conn:
            row = conn.execute("SELECT subject_id FROM sessions WHERE id = ?", (session_id,)).fetchone()
            if row is None:
                raise NotFoundError("session", session_id)
            cursor = conn.execute(
                "INSERT INTO identifications (session_id, subject_id, status, options, created_at, uuid)"
                " VALUES (?, ?, 'running', ?, ?, ?)",
                (session_id, row[0], dumps_json(options), to_db_time(utc_now()), str(uuid.uuid4())),
            )
        return self.queries.get_identification(int(cursor.lastrowid or 0))

    def finish_identification(
        self,
        identification_id: int,
        status: IdentificationStatus,
        reason: str = "",
        result: dict[str, Any] | None = None,
    ) -> IdentificationRecord:
        """Close a running identification with its outcome and result."""
        if status is IdentificationStatus.RUNNING:
            raise StoreError("an identification cannot be finished as running")
        with self._transaction() as conn:
            require(conn, "identifications", "identification", identification_id)
            done = conn.execute(
                "UPDATE identifications SET status = ?, reason = ?, result = ?, finished_at = ?"
                " WHERE id = ? AND status = 'running' RETURNING uuid",
                (str(status), reason, dumps_json(result or {}), to_db_time(utc_now()), identification_id),
            ).fetchone()
            if done is not None:
                queue_item(conn, IDENTIFICATION_KIND, done[0])  # finished: it never changes again
        return self.queries.get_identification(identification_id)

    def fail_unfinished_identifications(self, reason: str = FAILED_AT_START) -> int:
        """Mark identifications left ``running`` by a previous process ``failed``; how many."""
        with self._transaction() as conn:
            failed = conn.execute(
                "UPDATE identifications SET status = 'failed', reason = ?, finished_at = ? WHERE status = 'running'"
                " RETURNING uuid",
                (reason, to_db_time(utc_now())),
            ).fetchall()
            for (identification_uuid,) in failed:
                queue_item(conn, IDENTIFICATION_KIND, identification_uuid)
        return len(failed)

    def accept_identification(
        self, identification_id: int, plant_overrides: dict[str, Any], provenance: str
    ) -> SubjectModel:
        """Make an identification the subject's model: new overrides, a new version.

        Raises:
            NotFoundError: No such identification.
            StoreError: It is not ``done``, was accepted already, or has no subject.
        """
        overrides = check_overrides(plant_overrides)
        with self._transaction() as conn:
            row = conn.execute(
                f"SELECT {IDENTIFICATION_COLUMNS} FROM identifications AS i WHERE i.id = ?", (identification_id,)
            ).fetchone()
            if row is None:
                raise NotFoundError("identification", identification_id)
            session_id, subject_id, status, accepted = row[1], row[2], row[3], row[9]
            if status != IdentificationStatus.DONE:
                raise StoreError(f"identification {identification_id} is {status}, not done: nothing to accept")
            if accepted is not None:
                raise StoreError(f"identification {identification_id} was accepted already")
            if subject_id is None:
                raise StoreError(f"session {session_id} has no subject whose model could change")
            conn.execute("UPDATE subjects SET plant_overrides = ? WHERE id = ?", (overrides, subject_id))
            subject_uuid = conn.execute("SELECT uuid FROM subjects WHERE id = ?", (subject_id,)).fetchone()[0]
            # An edit like any other: every device's copy of the patient, and so its controller, follows.
            record_edits(
                conn, subject_uuid, {"plant_overrides": loads_json(overrides, {})}, self.device_id, self.clock()
            )
            model_id = insert_model(
                conn,
                subject_id,
                overrides,
                provenance,
                source_session_id=session_id,
                identification_id=identification_id,
            )
            model = conn.execute(f"SELECT {MODEL_COLUMNS} FROM subject_models WHERE id = ?", (model_id,)).fetchone()
        return model_from_row(tuple(model))
