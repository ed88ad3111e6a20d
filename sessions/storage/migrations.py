"""Numbered schema migrations, recorded in the database itself.

Each migration runs in its own ``BEGIN IMMEDIATE`` transaction together with its
bookkeeping: a row in ``schema_migrations (version, name, applied_at)`` and
``PRAGMA user_version = version`` (the header field is transactional), so a file is
always exactly at one version and a crash mid-migration leaves the previous one. The
version is re-read inside the transaction, so two processes opening the same old file
at once do not apply a migration twice.

A file newer than this code (``user_version``, or a migration recorded in
``schema_migrations``, above :data:`LATEST_VERSION`) is refused
with :class:`~sessions.errors.SchemaError` rather than half-understood.

Never edit a released migration; add the next one.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Callable
from dataclasses import dataclass

from sessions.errors import SchemaError
from sessions.storage.clinic_schema import apply_identity_outbox
from sessions.storage.layout import LAYOUT_VERSION, unpack_chunk
from sessions.storage.model_sql import apply_model_uuids, create_model_tables
from sessions.storage.overview import OVERVIEW_STEP_TICKS, compute_entries, pack_entries
from sessions.storage.rebuild import STATUSES_V3, apply_start_statuses
from sessions.storage.shared_schema import apply_shared_notes, apply_shared_protocols
from sessions.storage.values import to_db_time, utc_now

_V1_CORE = """
CREATE TABLE subjects (
    id INTEGER PRIMARY KEY,
    code TEXT NOT NULL UNIQUE COLLATE NOCASE CHECK (length(trim(code)) > 0),
    body_mass_kg REAL,
    height_m REAL,
    plant_overrides TEXT NOT NULL DEFAULT '{}',
    notes TEXT NOT NULL DEFAULT '',
    created_at TEXT NOT NULL
);

CREATE TABLE sessions (
    id INTEGER PRIMARY KEY,
    subject_id INTEGER REFERENCES subjects(id) ON DELETE RESTRICT,
    config TEXT NOT NULL DEFAULT '{}',
    controller TEXT,
    trajectory_kind TEXT,
    backend TEXT,
    software_version TEXT,
    period_s REAL NOT NULL CHECK (period_s > 0),
    status TEXT NOT NULL
        CHECK (status IN ('running', 'completed', 'stopped', 'faulted', 'aborted')),
    reason TEXT NOT NULL DEFAULT '',
    started_at TEXT NOT NULL,
    ended_at TEXT,
    duration_s REAL,
    n_samples INTEGER NOT NULL DEFAULT 0,
    rmse_rad REAL,
    max_abs_error_rad REAL,
    max_abs_torque_nm REAL,
    kp_limit_s REAL,
    ki_limit_s REAL,
    kd_limit_s REAL,
    timing TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX sessions_by_start ON sessions (started_at);
CREATE INDEX sessions_by_subject ON sessions (subject_id, started_at);
CREATE INDEX sessions_by_status ON sessions (status, started_at);
CREATE INDEX sessions_by_controller ON sessions (controller, started_at);

CREATE TABLE events (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    tick INTEGER NOT NULL,
    t_s REAL NOT NULL,
    kind TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    data TEXT NOT NULL DEFAULT '{}',
    wall_time_s REAL NOT NULL
);
CREATE INDEX events_by_session ON events (session_id, tick);

CREATE TABLE samples (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    chunk_index INTEGER NOT NULL,
    first_tick INTEGER NOT NULL,
    n INTEGER NOT NULL CHECK (n > 0),
    t0_s REAL NOT NULL,
    t1_s REAL NOT NULL,
    layout INTEGER NOT NULL,
    err_n INTEGER NOT NULL,
    err_sq_sum_rad2 REAL NOT NULL,
    max_abs_err_rad REAL NOT NULL,
    max_abs_tau_nm REAL NOT NULL,
    n_kp_limit INTEGER NOT NULL,
    n_ki_limit INTEGER NOT NULL,
    n_kd_limit INTEGER NOT NULL,
    data BLOB NOT NULL,
    UNIQUE (session_id, chunk_index)
);
CREATE INDEX samples_by_time ON samples (session_id, t0_s);
"""

_V2_OVERVIEW = """
CREATE TABLE sample_overview (
    session_id INTEGER NOT NULL,
    chunk_index INTEGER NOT NULL,
    step_ticks INTEGER NOT NULL,
    n_entries INTEGER NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (session_id, chunk_index),
    FOREIGN KEY (session_id, chunk_index)
        REFERENCES samples (session_id, chunk_index) ON DELETE CASCADE
);
"""


def _execute_script(conn: sqlite3.Connection, script: str) -> None:
    # executescript() would COMMIT the open transaction; run statement by statement.
    for statement in script.split(";"):
        if statement.strip():
            conn.execute(statement)


def _v1(conn: sqlite3.Connection) -> None:
    _execute_script(conn, _V1_CORE)


def _v2(conn: sqlite3.Connection) -> None:
    """Add the plot overview and backfill it for the chunks already recorded."""
    _execute_script(conn, _V2_OVERVIEW)
    last_id = 0
    while True:
        rows = conn.execute(
            "SELECT s.id, s.session_id, s.chunk_index, s.first_tick, s.n, s.layout, s.data,"
            " x.period_s FROM samples AS s JOIN sessions AS x ON x.id = s.session_id"
            " WHERE s.id > ? ORDER BY s.id LIMIT 256",
            (last_id,),
        ).fetchall()
        if not rows:
            return
        for row_id, session_id, chunk_index, first_tick, n, layout, data, period_s in rows:
            last_id = row_id
            if layout != LAYOUT_VERSION:
                continue
            cols = unpack_chunk(data, first_tick, n, period_s)
            entries = compute_entries(first_tick, cols.t_s, cols.analog, cols.flags)
            conn.execute(
                "INSERT INTO sample_overview (session_id, chunk_index, step_ticks, n_entries,"
                " data) VALUES (?, ?, ?, ?, ?)",
                (session_id, chunk_index, OVERVIEW_STEP_TICKS, len(entries), pack_entries(entries)),
            )


_SESSIONS_V3 = _V1_CORE[_V1_CORE.index("CREATE TABLE sessions") : _V1_CORE.index("CREATE TABLE events")].replace(
    "'running', 'completed', 'stopped', 'faulted', 'aborted'",
    STATUSES_V3,
)

_V3_DEVICE = """
CREATE TABLE device_profile (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    motor_model TEXT NOT NULL,
    firmware TEXT NOT NULL,
    motor_id INTEGER NOT NULL CHECK (motor_id BETWEEN 1 AND 255),
    angle_offset_rad REAL NOT NULL,
    direction INTEGER NOT NULL CHECK (direction IN (-1, 1)),
    torque_scale REAL NOT NULL CHECK (torque_scale > 0),
    zeroed_at TEXT,
    updated_at TEXT NOT NULL
);
"""


def _v3(conn: sqlite3.Connection) -> None:
    """Sessions may end ``estopped``; the device profile (calibration) table.

    SQLite cannot change a CHECK constraint in place: the sessions table is rebuilt
    (SQLite's documented procedure: new table, copy, drop, rename, indexes), with
    foreign keys off so that dropping the old table deletes nothing that refers to it.
    """
    columns = [row[1] for row in conn.execute("PRAGMA table_info(sessions)")]
    names = ", ".join(columns)
    table, indexes = _SESSIONS_V3.split("CREATE INDEX", 1)
    _execute_script(conn, table.replace("CREATE TABLE sessions", "CREATE TABLE sessions_v3", 1))
    conn.execute(f"INSERT INTO sessions_v3 ({names}) SELECT {names} FROM sessions")
    conn.execute("DROP TABLE sessions")
    conn.execute("ALTER TABLE sessions_v3 RENAME TO sessions")
    _execute_script(conn, "CREATE INDEX" + indexes)
    _execute_script(conn, _V3_DEVICE)
    broken = conn.execute("PRAGMA foreign_key_check").fetchall()
    if broken:
        raise SchemaError(f"migration 3 would break {len(broken)} foreign key reference(s)")


_WORKFLOW = """
ALTER TABLE subjects ADD COLUMN affected_side TEXT NOT NULL DEFAULT ''
    CHECK (affected_side IN ('', 'left', 'right', 'both'));
ALTER TABLE subjects ADD COLUMN diagnosis TEXT NOT NULL DEFAULT '';

CREATE TABLE protocols (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL CHECK (length(trim(name)) > 0),
    subject_id INTEGER REFERENCES subjects(id) ON DELETE CASCADE,
    description TEXT NOT NULL DEFAULT '',
    settings TEXT NOT NULL DEFAULT '{}',
    created_at TEXT NOT NULL,
    updated_at TEXT NOT NULL
);
CREATE INDEX protocols_by_subject ON protocols (subject_id, name);

CREATE TABLE session_notes (
    session_id INTEGER PRIMARY KEY REFERENCES sessions(id) ON DELETE CASCADE,
    note TEXT NOT NULL DEFAULT '',
    borg_cr10 REAL CHECK (borg_cr10 IS NULL OR borg_cr10 BETWEEN 0 AND 10),
    pain_nrs INTEGER CHECK (pain_nrs IS NULL OR pain_nrs BETWEEN 0 AND 10),
    therapist_initials TEXT NOT NULL DEFAULT '',
    updated_at TEXT NOT NULL
);

CREATE TABLE session_metrics (
    session_id INTEGER PRIMARY KEY REFERENCES sessions(id) ON DELETE CASCADE,
    exercise_samples INTEGER NOT NULL,
    q_min_rad REAL,
    q_max_rad REAL,
    peak_abs_torque_nm REAL,
    mean_abs_torque_nm REAL,
    final_kp REAL,
    final_ki REAL,
    final_kd REAL
);
"""


def _workflow(conn: sqlite3.Connection) -> None:
    """The therapist's records: a patient's affected side and diagnosis, protocols, notes, metrics.

    - ``subjects.affected_side`` ('', 'left', 'right', 'both') and ``subjects.diagnosis``
      (free text; no names).
    - ``protocols``: saved exercise settings (``settings``: the JSON body of a session
      start without ``subject_id``), one patient's (``subject_id``) or shared (NULL).
      A session started from one keeps its own copy in its configuration.
    - ``session_notes``: one row per session, editable after it: the therapist's note,
      the patient's effort (Borg CR10, 0-10) and pain (0-10) ratings, the initials.
    - ``session_metrics``: per session, over its exercise samples (fade-in, wind-down
      and safe stop left out): the knee angle's range, peak and mean absolute torque,
      the gains at the end. Written when a session is closed; sessions closed before
      this table existed are computed when read.
    """
    _execute_script(conn, _WORKFLOW)


@dataclass(frozen=True, slots=True)
class Migration:
    """One schema step: ``apply`` runs inside the migration's transaction.

    ``rebuilds_tables``: the step rebuilds a table others refer to, so foreign keys are
    off while it runs (checked with ``foreign_key_check`` before it commits).
    """

    version: int
    name: str
    apply: Callable[[sqlite3.Connection], None]
    rebuilds_tables: bool = False


MIGRATIONS: tuple[Migration, ...] = (
    Migration(1, "core tables: subjects, sessions, events, samples", _v1),
    Migration(2, "sample_overview for plot decimation, backfilled", _v2),
    Migration(3, "outcome 'estopped'; device_profile", _v3, rebuilds_tables=True),
    Migration(4, "subject models (provenance, history) and identifications", create_model_tables),
    Migration(5, "patients' side and diagnosis; protocols; session notes and metrics", _workflow),
    Migration(6, "clinic: device id, UUIDs of subjects and sessions, patient edits, outbox", apply_identity_outbox),
    Migration(7, "clinic: session notes merged per field (field times, note edits)", apply_shared_notes),
    Migration(8, "clinic: protocols shared (UUIDs, field times, protocol edits)", apply_shared_protocols),
    Migration(9, "clinic: model versions and identifications sent (UUIDs)", apply_model_uuids),
    Migration(10, "sessions written once at their start; refused starts kept", apply_start_statuses, True),
)

LATEST_VERSION = MIGRATIONS[-1].version


def schema_version(conn: sqlite3.Connection) -> int:
    """The file's schema version (``PRAGMA user_version``; 0 for a new file)."""
    return int(conn.execute("PRAGMA user_version").fetchone()[0])


def recorded_version(conn: sqlite3.Connection) -> int:
    """The newest migration the file records having had (0 without ``schema_migrations``)."""
    has_table = conn.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'schema_migrations'")
    if has_table.fetchone() is None:
        return 0
    return int(conn.execute("SELECT coalesce(max(version), 0) FROM schema_migrations").fetchone()[0])


def check_not_newer(conn: sqlite3.Connection) -> int:
    """Refuse a file written by newer software (its ``user_version`` or a migration it records); its version."""
    version = schema_version(conn)
    newest = max(version, recorded_version(conn))
    if newest > LATEST_VERSION:
        raise SchemaError(
            f"database schema version {newest} is newer than this software "
            f"(knows up to {LATEST_VERSION}); upgrade the software"
        )
    return version


def migrate(conn: sqlite3.Connection, target: int | None = None) -> list[int]:
    """Apply the pending migrations up to ``target`` (default: all).

    Args:
        conn: A writer connection in autocommit mode (``isolation_level=None``).
        target: Stop at this version (tests build "old" files with it).

    Returns:
        The versions applied now (empty when the file was up to date).

    Raises:
        SchemaError: The file is newer than this code.
    """
    target = LATEST_VERSION if target is None else target
    applied: list[int] = []
    if check_not_newer(conn) >= target:
        return applied
    conn.execute(
        "CREATE TABLE IF NOT EXISTS schema_migrations ("
        " version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at TEXT NOT NULL)"
    )
    for migration in MIGRATIONS:
        if migration.version > target:
            break
        if _apply(conn, migration):
            applied.append(migration.version)
    return applied


def _apply(conn: sqlite3.Connection, migration: Migration) -> bool:
    """Run one migration in its own transaction; False when another process ran it first."""
    foreign_keys = int(conn.execute("PRAGMA foreign_keys").fetchone()[0])
    if migration.rebuilds_tables:
        conn.execute("PRAGMA foreign_keys = OFF")  # a no-op inside a transaction: set before
    try:
        conn.execute("BEGIN IMMEDIATE")
        try:
            if check_not_newer(conn) >= migration.version:
                conn.execute("ROLLBACK")
                return False
            migration.apply(conn)
            conn.execute(
                "INSERT INTO schema_migrations (version, name, applied_at) VALUES (?, ?, ?)",
                (migration.version, migration.name, to_db_time(utc_now())),
            )
            # PRAGMA takes no parameters; the value is an int from MIGRATIONS.
            conn.execute(f"PRAGMA user_version = {int(migration.version)}")
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
    finally:
        if migration.rebuilds_tables:
            conn.execute(f"PRAGMA foreign_keys = {'ON' if foreign_keys else 'OFF'}")
    return True
