"""The clinic database's schema: numbered migrations recorded in ``schema_migrations``.

As in the device's SQLite (:mod:`sessions.storage.migrations`): each migration runs in a
transaction with its row in ``schema_migrations (version, name, applied_at)``, under an
advisory lock so that two devices connecting at once do not both apply it; a database
newer than this code is refused.

The tables mirror the device's (same names and columns, so :mod:`sessions.history`
queries both), with what a clinic adds: ``uuid`` and ``device_id`` on sessions, the
device's own id of each session (``local_id``), ``devices`` and ``device_profiles``,
the patients' merge bookkeeping (``field_times``, ``revision``, ``conflict_with``,
``merged_into``) and ``subject_history`` (every edit, also those that lost); session notes
and protocols are merged the same way (``session_note_history``, ``protocol_history``).
Samples keep the device's chunk layout (``bytea``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sessions.errors import SchemaError
from sessions.storage.rebuild import STATUSES_V10

_LOCK_KEY = 0x6F7274686F  # "ortho": the advisory lock of migrations

_V1 = """
CREATE SEQUENCE subject_revision;
CREATE TABLE devices (
    device_id uuid PRIMARY KEY,
    first_seen timestamptz NOT NULL DEFAULT now(),
    last_seen timestamptz NOT NULL DEFAULT now(),
    software_version text
);
CREATE TABLE device_profiles (
    device_id uuid PRIMARY KEY REFERENCES devices (device_id),
    motor_model text NOT NULL,
    firmware text NOT NULL,
    motor_id integer NOT NULL,
    angle_offset_rad double precision NOT NULL,
    direction integer NOT NULL,
    torque_scale double precision NOT NULL,
    zeroed_at text,
    updated_at timestamptz NOT NULL
);
CREATE TABLE subjects (
    id bigserial PRIMARY KEY,
    uuid uuid NOT NULL UNIQUE,
    code text NOT NULL CHECK (length(trim(code)) > 0),
    body_mass_kg double precision,
    height_m double precision,
    plant_overrides jsonb NOT NULL DEFAULT '{}',
    notes text NOT NULL DEFAULT '',
    created_at timestamptz NOT NULL,
    origin_device text,
    field_times jsonb NOT NULL DEFAULT '{}',
    revision bigint NOT NULL DEFAULT nextval('subject_revision'),
    conflict_with uuid,
    merged_into uuid
);
CREATE UNIQUE INDEX subjects_code_unique ON subjects (lower(code))
    WHERE conflict_with IS NULL AND merged_into IS NULL;
CREATE INDEX subjects_by_revision ON subjects (revision);
CREATE TABLE subject_history (
    edit_uuid uuid PRIMARY KEY,
    subject_uuid uuid NOT NULL,
    field text NOT NULL,
    value jsonb,
    edited_at timestamptz NOT NULL,
    device_id text NOT NULL,
    received_at timestamptz NOT NULL DEFAULT now()
);
CREATE INDEX subject_history_by_subject ON subject_history (subject_uuid, field, edited_at);
CREATE TABLE sessions (
    id bigserial PRIMARY KEY,
    uuid uuid NOT NULL UNIQUE,
    device_id uuid NOT NULL REFERENCES devices (device_id),
    local_id bigint NOT NULL,
    subject_id bigint REFERENCES subjects (id),
    config jsonb NOT NULL DEFAULT '{}',
    controller text,
    trajectory_kind text,
    backend text,
    software_version text,
    period_s double precision NOT NULL CHECK (period_s > 0),
    status text NOT NULL
        CHECK (status IN ('running', 'completed', 'stopped', 'estopped', 'faulted', 'aborted')),
    reason text NOT NULL DEFAULT '',
    started_at timestamptz NOT NULL,
    ended_at timestamptz,
    duration_s double precision,
    n_samples bigint NOT NULL DEFAULT 0,
    rmse_rad double precision,
    max_abs_error_rad double precision,
    max_abs_torque_nm double precision,
    kp_limit_s double precision,
    ki_limit_s double precision,
    kd_limit_s double precision,
    timing jsonb NOT NULL DEFAULT '{}',
    uploaded_at timestamptz NOT NULL DEFAULT now(),
    UNIQUE (device_id, local_id)
);
CREATE INDEX sessions_by_start ON sessions (started_at DESC, id DESC);
CREATE INDEX sessions_by_subject ON sessions (subject_id, started_at);
CREATE INDEX sessions_by_device ON sessions (device_id, started_at DESC);
CREATE INDEX sessions_by_status ON sessions (status, started_at);
CREATE TABLE events (
    id bigserial PRIMARY KEY,
    session_id bigint NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
    tick bigint NOT NULL,
    t_s double precision NOT NULL,
    kind text NOT NULL,
    reason text NOT NULL DEFAULT '',
    data jsonb NOT NULL DEFAULT '{}',
    wall_time_s double precision NOT NULL
);
CREATE INDEX events_by_session ON events (session_id, tick);
CREATE TABLE samples (
    session_id bigint NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
    chunk_index integer NOT NULL,
    first_tick bigint NOT NULL,
    n integer NOT NULL CHECK (n > 0),
    t0_s double precision NOT NULL,
    t1_s double precision NOT NULL,
    layout integer NOT NULL,
    err_n integer NOT NULL,
    err_sq_sum_rad2 double precision NOT NULL,
    max_abs_err_rad double precision NOT NULL,
    max_abs_tau_nm double precision NOT NULL,
    n_kp_limit integer NOT NULL,
    n_ki_limit integer NOT NULL,
    n_kd_limit integer NOT NULL,
    data bytea NOT NULL,
    PRIMARY KEY (session_id, chunk_index)
);
CREATE TABLE sample_overview (
    session_id bigint NOT NULL,
    chunk_index integer NOT NULL,
    step_ticks integer NOT NULL,
    n_entries integer NOT NULL,
    data bytea NOT NULL,
    PRIMARY KEY (session_id, chunk_index),
    FOREIGN KEY (session_id, chunk_index) REFERENCES samples (session_id, chunk_index) ON DELETE CASCADE
);
"""


@dataclass(frozen=True, slots=True)
class PgMigration:
    """One schema step of the clinic database (``apply`` runs inside its transaction)."""

    version: int
    name: str
    apply: Callable[[Any], None]


def _script(sql: str) -> Callable[[Any], None]:
    def run(conn: Any) -> None:
        for statement in sql.split(";"):
            if statement.strip():
                conn.execute(statement)

    return run


_V2 = """
ALTER TABLE subjects ADD COLUMN affected_side text NOT NULL DEFAULT '';
ALTER TABLE subjects ADD COLUMN diagnosis text NOT NULL DEFAULT ''
"""

_MERGED_COLUMNS = """
    created_at timestamptz NOT NULL,
    origin_device text,
    field_times jsonb NOT NULL DEFAULT '{{}}',
    revision bigint NOT NULL DEFAULT nextval('{sequence}'),
    conflict_with uuid,
    merged_into uuid
"""
"""The merge bookkeeping of a field-merged table (:mod:`sessions.storage.lww`)."""

_HISTORY = """
CREATE TABLE {name} (
    edit_uuid uuid PRIMARY KEY,
    record_uuid uuid NOT NULL,
    field text NOT NULL,
    value jsonb,
    edited_at timestamptz NOT NULL,
    device_id text NOT NULL,
    received_at timestamptz NOT NULL DEFAULT now()
);
CREATE INDEX {name}_by_record ON {name} (record_uuid, field, edited_at)
"""
"""Every edit of a field-merged table's records, winners and losers."""

_V3 = (
    """
CREATE SEQUENCE session_note_revision;
CREATE TABLE session_notes (
    id bigserial PRIMARY KEY,
    uuid uuid NOT NULL UNIQUE,
    note text NOT NULL DEFAULT '',
    borg_cr10 double precision CHECK (borg_cr10 IS NULL OR borg_cr10 BETWEEN 0 AND 10),
    pain_nrs integer CHECK (pain_nrs IS NULL OR pain_nrs BETWEEN 0 AND 10),
    therapist_initials text NOT NULL DEFAULT '',"""
    + _MERGED_COLUMNS.format(sequence="session_note_revision")
    + """);
CREATE INDEX session_notes_by_revision ON session_notes (revision);"""
    + _HISTORY.format(name="session_note_history")
)
"""Session notes and ratings, one record per session named by the session's uuid (no
reference to ``sessions``: a note may arrive before its session)."""

_V4 = (
    """
CREATE SEQUENCE protocol_revision;
CREATE TABLE protocols (
    id bigserial PRIMARY KEY,
    uuid uuid NOT NULL UNIQUE,
    name text NOT NULL DEFAULT '',
    subject_uuid text,
    description text NOT NULL DEFAULT '',
    settings jsonb NOT NULL DEFAULT '{}',
    deleted boolean NOT NULL DEFAULT false,"""
    + _MERGED_COLUMNS.format(sequence="protocol_revision")
    + """);
CREATE INDEX protocols_by_revision ON protocols (revision);
CREATE INDEX protocols_by_subject ON protocols (subject_uuid, name);"""
    + _HISTORY.format(name="protocol_history")
)
"""Protocols shared by every device; a patient's names the patient by uuid (``subject_uuid``)."""

_V5 = """
CREATE TABLE session_metrics (
    session_id bigint PRIMARY KEY REFERENCES sessions(id) ON DELETE CASCADE,
    exercise_samples bigint NOT NULL,
    q_min_rad double precision,
    q_max_rad double precision,
    peak_abs_torque_nm double precision,
    mean_abs_torque_nm double precision,
    final_kp double precision,
    final_ki double precision,
    final_kd double precision
);
"""
"""A session's progress measures as its device computed them when it closed the session
(:mod:`sessions.storage.metrics`), sent with the session: the station's progress view
does not read every sample. A session sent before this table existed has no row."""

_V6 = """
CREATE TABLE identifications (
    id bigserial PRIMARY KEY,
    uuid uuid NOT NULL UNIQUE,
    device_id uuid NOT NULL REFERENCES devices (device_id),
    session_id bigint NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
    subject_id bigint REFERENCES subjects (id),
    status text NOT NULL CHECK (status IN ('done', 'refused', 'failed')),
    reason text NOT NULL DEFAULT '',
    options jsonb NOT NULL DEFAULT '{}',
    result jsonb NOT NULL DEFAULT '{}',
    created_at timestamptz NOT NULL,
    finished_at timestamptz
);
CREATE INDEX identifications_by_session ON identifications (session_id, id);
CREATE INDEX identifications_by_subject ON identifications (subject_id, created_at);
CREATE TABLE subject_models (
    id bigserial PRIMARY KEY,
    uuid uuid NOT NULL UNIQUE,
    device_id uuid NOT NULL REFERENCES devices (device_id),
    subject_id bigint NOT NULL REFERENCES subjects (id),
    device_version integer NOT NULL,
    plant_overrides jsonb NOT NULL DEFAULT '{}',
    provenance text NOT NULL,
    source_session_id bigint REFERENCES sessions (id) ON DELETE SET NULL,
    identification_id bigint REFERENCES identifications (id) ON DELETE SET NULL,
    created_at timestamptz NOT NULL
);
CREATE INDEX subject_models_by_subject ON subject_models (subject_id, created_at, id);
"""
"""Every device's model versions of its patients and its finished identifications, sent
once each: the station shows a patient's model history and passive dynamics across
devices. A version's number on its device is ``device_version``; the clinic numbers a
patient's versions by time."""

_V7 = f"""
ALTER TABLE sessions DROP CONSTRAINT sessions_status_check;
ALTER TABLE sessions ADD CONSTRAINT sessions_status_check CHECK (status IN ({STATUSES_V10}));
"""
"""A device's session row is written once at its start; a refused start is kept (and sent)
as ``refused``."""

PG_MIGRATIONS: tuple[PgMigration, ...] = (
    PgMigration(1, "devices, subjects with merge bookkeeping, sessions, events, samples (bytea chunks)", _script(_V1)),
    PgMigration(2, "patients' affected side and diagnosis", _script(_V2)),
    PgMigration(3, "session notes and ratings, merged per field, with their history", _script(_V3)),
    PgMigration(4, "protocols shared by every device, merged per field, with their history", _script(_V4)),
    PgMigration(5, "sessions' progress measures, sent with the session", _script(_V5)),
    PgMigration(6, "model versions and identifications of every device, sent once", _script(_V6)),
    PgMigration(7, "sessions may be 'starting' or 'refused' (a refused start is kept)", _script(_V7)),
)

PG_LATEST_VERSION = PG_MIGRATIONS[-1].version


def pg_schema_version(conn: Any) -> int:
    """The clinic database's version (0 before the first migration)."""
    exists = conn.execute("SELECT to_regclass('schema_migrations') IS NOT NULL").fetchone()[0]
    if not exists:
        return 0
    return int(conn.execute("SELECT COALESCE(MAX(version), 0) FROM schema_migrations").fetchone()[0])


def check_pg_version(conn: Any) -> int:
    """The version; refuse a database newer than this software or older than it (for readers).

    Raises:
        SchemaError: The version is not :data:`PG_LATEST_VERSION`.
    """
    version = pg_schema_version(conn)
    if version > PG_LATEST_VERSION:
        raise SchemaError(
            f"clinic database schema version {version} is newer than this software "
            f"(knows up to {PG_LATEST_VERSION}); upgrade the software"
        )
    if version < PG_LATEST_VERSION:
        raise SchemaError(
            f"clinic database schema version {version} is older than {PG_LATEST_VERSION}; "
            "a device's server (or the station at its start) migrates it"
        )
    return version


def migrate_pg(conn: Any) -> list[int]:
    """Apply the pending migrations, each in its own transaction; the versions applied now.

    The connection holds the migrations' advisory lock (session level) from the first
    pending migration to the last, so of several connections migrating at once one
    applies them all and the others find nothing left to do.

    Args:
        conn: A psycopg connection not inside a transaction.

    Raises:
        SchemaError: The database is newer than this code.
    """
    current = pg_schema_version(conn)
    conn.commit()
    if current == PG_LATEST_VERSION:
        return []  # nothing to do: a role without CREATE rights (the station's) gets here
    conn.execute("SELECT pg_advisory_lock(%s)", (_LOCK_KEY,))
    conn.commit()
    try:
        return _apply_pending(conn)
    finally:
        if not conn.broken:  # a lost connection has lost its lock with it
            conn.rollback()
            conn.execute("SELECT pg_advisory_unlock(%s)", (_LOCK_KEY,))
            conn.commit()


def _apply_pending(conn: Any) -> list[int]:
    """The migrations not applied yet, each in its own transaction (under the caller's lock)."""
    applied: list[int] = []
    with conn.transaction():
        conn.execute(
            "CREATE TABLE IF NOT EXISTS schema_migrations ("
            " version integer PRIMARY KEY, name text NOT NULL, applied_at timestamptz NOT NULL DEFAULT now())"
        )
    for migration in PG_MIGRATIONS:
        with conn.transaction():
            version = pg_schema_version(conn)
            if version > PG_LATEST_VERSION:
                raise SchemaError(
                    f"clinic database schema version {version} is newer than this software "
                    f"(knows up to {PG_LATEST_VERSION}); upgrade the software"
                )
            if version >= migration.version:
                continue
            migration.apply(conn)
            conn.execute(
                "INSERT INTO schema_migrations (version, name) VALUES (%s, %s)", (migration.version, migration.name)
            )
            applied.append(migration.version)
    return applied
