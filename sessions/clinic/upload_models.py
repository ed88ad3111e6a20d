"""Sending a patient's model versions and finished identifications to the clinic.

Both are written once and never changed on the device (an identification is sent when
it is finished; accepting it makes a new model version), so each is one ``INSERT ... ON
CONFLICT (uuid) DO NOTHING``: at least once, never twice. They name their session,
identification and patient by uuid, mapped to the clinic's ids (a patient merged in the
clinic is followed to the one it became). A row deleted on the device before it was sent
is skipped.
"""

from __future__ import annotations

import sqlite3
from typing import Any

from sessions.clinic.upload import SubjectNotInClinicError, clinic_subject_id


def _clinic_id(pg: Any, table: str, row_uuid: str | None) -> int | None:
    if row_uuid is None:
        return None
    row = pg.execute(f"SELECT id FROM {table} WHERE uuid = %s", (row_uuid,)).fetchone()
    if row is None:
        raise SubjectNotInClinicError(f"{table} {row_uuid} is not in the clinic database yet")
    return int(row[0])


def upload_identification(pg: Any, local: sqlite3.Connection, device_id: str, identification_uuid: str) -> bool:
    """Send one finished identification; False when the clinic had it (or it is gone here)."""
    row = local.execute(
        "SELECT s.uuid, subj.uuid, i.status, i.reason, i.options, i.result, i.created_at, i.finished_at"
        " FROM identifications AS i JOIN sessions AS s ON s.id = i.session_id"
        " LEFT JOIN subjects AS subj ON subj.id = i.subject_id WHERE i.uuid = ? AND i.status != 'running'",
        (identification_uuid,),
    ).fetchone()
    if row is None:
        return False
    session_uuid, subject_uuid, *rest = row
    with pg.transaction():
        subject = None if subject_uuid is None else clinic_subject_id(pg, subject_uuid)
        done = pg.execute(
            "INSERT INTO identifications (uuid, device_id, session_id, subject_id, status, reason, options, result,"
            " created_at, finished_at) VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s, %s)"
            " ON CONFLICT (uuid) DO NOTHING RETURNING id",
            (identification_uuid, device_id, _clinic_id(pg, "sessions", session_uuid), subject, *rest),
        ).fetchone()
    return done is not None


def upload_model(pg: Any, local: sqlite3.Connection, device_id: str, model_uuid: str) -> bool:
    """Send one model version; False when the clinic had it (or it is gone here)."""
    row = local.execute(
        "SELECT subj.uuid, m.version, m.plant_overrides, m.provenance, s.uuid, i.uuid, m.created_at"
        " FROM subject_models AS m JOIN subjects AS subj ON subj.id = m.subject_id"
        " LEFT JOIN sessions AS s ON s.id = m.source_session_id"
        " LEFT JOIN identifications AS i ON i.id = m.identification_id WHERE m.uuid = ?",
        (model_uuid,),
    ).fetchone()
    if row is None:
        return False
    subject_uuid, version, overrides, provenance, session_uuid, identification_uuid, created_at = row
    with pg.transaction():
        done = pg.execute(
            "INSERT INTO subject_models (uuid, device_id, subject_id, device_version, plant_overrides, provenance,"
            " source_session_id, identification_id, created_at) VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s)"
            " ON CONFLICT (uuid) DO NOTHING RETURNING id",
            (
                model_uuid,
                device_id,
                clinic_subject_id(pg, subject_uuid),
                version,
                overrides,
                provenance,
                _clinic_id(pg, "sessions", session_uuid),
                _clinic_id(pg, "identifications", identification_uuid),
                created_at,
            ),
        ).fetchone()
    return done is not None
