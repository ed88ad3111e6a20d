"""SQL of the subject models and the identifications (tables of migration "subject models").

Parameterised statements only. The writer's side is
:class:`~sessions.storage.model_writes.ModelWriter`, the reader's the methods of
:class:`~sessions.reader.SessionReader` that call the queries here.
"""

from __future__ import annotations

import sqlite3
import uuid
from typing import Any

from sessions.plant_models import ANTHROPOMETRIC, IdentificationRecord, SubjectModel
from sessions.storage.clinic_schema import queue_item
from sessions.storage.values import from_db_time, loads_json, to_db_time, utc_now

MODEL_TABLES = """
CREATE TABLE subject_models (
    id INTEGER PRIMARY KEY,
    subject_id INTEGER NOT NULL REFERENCES subjects(id) ON DELETE CASCADE,
    version INTEGER NOT NULL CHECK (version >= 1),
    plant_overrides TEXT NOT NULL DEFAULT '{}',
    provenance TEXT NOT NULL CHECK (length(provenance) > 0),
    source_session_id INTEGER REFERENCES sessions(id) ON DELETE SET NULL,
    identification_id INTEGER REFERENCES identifications(id) ON DELETE SET NULL,
    created_at TEXT NOT NULL,
    UNIQUE (subject_id, version)
);
CREATE TABLE identifications (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    subject_id INTEGER REFERENCES subjects(id) ON DELETE CASCADE,
    status TEXT NOT NULL CHECK (status IN ('running', 'done', 'refused', 'failed')),
    reason TEXT NOT NULL DEFAULT '',
    options TEXT NOT NULL DEFAULT '{}',
    result TEXT NOT NULL DEFAULT '{}',
    created_at TEXT NOT NULL,
    finished_at TEXT
);
CREATE INDEX identifications_by_session ON identifications (session_id, id);
CREATE INDEX identifications_by_subject ON identifications (subject_id, created_at)
"""


def create_model_tables(conn: sqlite3.Connection) -> None:
    """The two tables, and version 1 (``anthropometric``) of every subject's model."""
    for statement in MODEL_TABLES.split(";"):
        if statement.strip():
            conn.execute(statement)
    conn.execute(
        "INSERT INTO subject_models (subject_id, version, plant_overrides, provenance, created_at)"
        " SELECT id, 1, plant_overrides, ?, created_at FROM subjects",
        (ANTHROPOMETRIC,),
    )


MODEL_COLUMNS = "id, subject_id, version, plant_overrides, provenance, source_session_id, identification_id, created_at"
IDENTIFICATION_COLUMNS = (
    "i.id, i.session_id, i.subject_id, i.status, i.reason, i.options, i.result, i.created_at, i.finished_at,"
    " (SELECT m.id FROM subject_models AS m WHERE m.identification_id = i.id)"
)


def model_from_row(row: tuple[Any, ...]) -> SubjectModel:
    created = from_db_time(row[7])
    assert created is not None
    return SubjectModel(row[0], row[1], row[2], loads_json(row[3], {}), row[4], row[5], row[6], created)


def identification_from_row(row: tuple[Any, ...]) -> IdentificationRecord:
    created = from_db_time(row[7])
    assert created is not None
    return IdentificationRecord(
        id=row[0],
        session_id=row[1],
        subject_id=row[2],
        status=row[3],
        reason=row[4],
        options=loads_json(row[5], {}),
        result=loads_json(row[6], {}),
        created_at=created,
        finished_at=from_db_time(row[8]),
        accepted_model_id=row[9],
    )


def insert_model(
    conn: sqlite3.Connection,
    subject_id: int,
    overrides_json: str,
    provenance: str,
    *,
    source_session_id: int | None = None,
    identification_id: int | None = None,
    sent: bool = True,
) -> int:
    """Add the next version of a subject's model; its row id.

    ``sent``: queue it for the clinic database (not a version pulled from it).
    """
    row = conn.execute("SELECT COALESCE(MAX(version), 0) FROM subject_models WHERE subject_id = ?", (subject_id,))
    version = int(row.fetchone()[0]) + 1
    model_uuid = str(uuid.uuid4())
    cursor = conn.execute(
        "INSERT INTO subject_models (subject_id, version, plant_overrides, provenance, source_session_id,"
        " identification_id, created_at, uuid) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
        (
            subject_id,
            version,
            overrides_json,
            provenance,
            source_session_id,
            identification_id,
            to_db_time(utc_now()),
            model_uuid,
        ),
    )
    if sent:
        queue_item(conn, MODEL_KIND, model_uuid)
    return int(cursor.lastrowid or 0)


MODEL_KIND = "subject_model"
"""The outbox kind of a model version (sent once, never changed)."""

IDENTIFICATION_KIND = "identification"
"""The outbox kind of a finished identification (sent once it is finished)."""


def apply_model_uuids(conn: sqlite3.Connection) -> None:
    """The migration: a uuid for every model version and identification; those there queued for the clinic."""
    for table in ("subject_models", "identifications"):
        conn.execute(f"ALTER TABLE {table} ADD COLUMN uuid TEXT")
        ids = [r[0] for r in conn.execute(f"SELECT id FROM {table}")]
        conn.executemany(f"UPDATE {table} SET uuid = ? WHERE id = ?", [(str(uuid.uuid4()), i) for i in ids])
        conn.execute(f"CREATE UNIQUE INDEX {table}_by_uuid ON {table} (uuid)")
    for (identification_uuid,) in conn.execute("SELECT uuid FROM identifications WHERE status != 'running'").fetchall():
        queue_item(conn, IDENTIFICATION_KIND, identification_uuid)
    for (model_uuid,) in conn.execute("SELECT uuid FROM subject_models ORDER BY id").fetchall():
        queue_item(conn, MODEL_KIND, model_uuid)
