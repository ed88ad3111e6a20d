"""Identity on the device (device id, UUIDs, outbox) and the clinic schema's numbered migrations."""

from __future__ import annotations

import sqlite3
import threading
import uuid
from pathlib import Path

import pytest

from sessions import SchemaError, SessionStore
from sessions.clinic.connection import connect
from sessions.clinic.reader import ClinicReader
from sessions.clinic.schema import PG_LATEST_VERSION, PG_MIGRATIONS, migrate_pg, pg_schema_version
from sessions.storage.clinic_schema import SUBJECT_FIELDS
from sessions.storage.connection import connect_writer
from sessions.storage.migrations import migrate
from tests.support.clinic import record_sessions


def outbox(path: Path) -> list[tuple[str, str]]:
    with sqlite3.connect(path) as conn:
        return [(k, r) for k, r in conn.execute("SELECT kind, ref FROM outbox ORDER BY id")]


def test_device_id_is_made_once_and_kept(tmp_path: Path) -> None:
    path = tmp_path / "db.sqlite3"
    with SessionStore(path) as store:
        first = store.device_id
        assert uuid.UUID(first).version == 4
    with SessionStore(path) as store:
        assert store.device_id == first == store.queries.device_id
    with SessionStore(tmp_path / "other.sqlite3") as other:
        assert other.device_id != first


def test_sessions_and_subjects_get_uuids_and_are_queued(tmp_path: Path) -> None:
    path = tmp_path / "db.sqlite3"
    with SessionStore(path) as store:
        subject = store.create_subject("Q-1", body_mass_kg=70.0, height_m=1.7)
        store.update_subject(subject.id, notes="x")
        running = store.create_session(subject.id, {})
        (finished,) = record_sessions(store, subject.id, 1, 100)
        assert subject.uuid and store.queries.get_session(running).uuid
        kinds = [k for k, _ in outbox(path)]
        # Every field at creation, one edit; only the finished session.
        assert kinds.count("subject_edit") == len(SUBJECT_FIELDS) + 1
        assert ("session", finished) in outbox(path) and kinds.count("session") == 1
        store.finish_session(running, "stopped")
        assert kinds.count("session") + 1 == [k for k, _ in outbox(path)].count("session")


def test_an_old_file_gets_identity_and_queues_its_history(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite3"
    conn = connect_writer(path)
    migrate(conn, target=3)
    conn.execute("INSERT INTO subjects (code, created_at) VALUES ('OLD', '2025-01-01T00:00:00.000000+00:00')")
    conn.execute(
        "INSERT INTO sessions (subject_id, period_s, status, started_at) VALUES"
        " (1, 0.001, 'completed', '2025-01-01T10:00:00.000000+00:00'),"
        " (1, 0.001, 'running', '2025-01-02T10:00:00.000000+00:00')"
    )
    conn.close()
    with SessionStore(path) as store:
        sessions = store.queries.list_sessions()
        assert all(s.uuid for s in sessions) and len({s.uuid for s in sessions}) == 2
        assert store.queries.get_subject_by_code("old").uuid
    queued = outbox(path)
    assert [k for k, _ in queued].count("session") == 1  # the running one is queued when it ends
    assert [k for k, _ in queued].count("subject_edit") == len(SUBJECT_FIELDS)


def test_clinic_migrations_are_numbered_and_recorded(clinic_url: str) -> None:
    with connect(clinic_url) as conn:
        assert pg_schema_version(conn) == 0
        assert migrate_pg(conn) == [m.version for m in PG_MIGRATIONS]
        assert migrate_pg(conn) == []
        rows = conn.execute("SELECT version, name FROM schema_migrations ORDER BY version").fetchall()
        assert rows == [(m.version, m.name) for m in PG_MIGRATIONS]


def test_concurrent_migrations_apply_once(clinic_url: str) -> None:
    results: list[list[int]] = []

    def run() -> None:
        with connect(clinic_url) as conn:
            results.append(migrate_pg(conn))

    threads = [threading.Thread(target=run) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(results, key=len) == [[], [], [m.version for m in PG_MIGRATIONS]]


def test_a_newer_or_unmigrated_clinic_database_is_refused(clinic_url: str) -> None:
    with pytest.raises(SchemaError, match="older"):
        ClinicReader(clinic_url)
    with connect(clinic_url) as conn:
        migrate_pg(conn)
        conn.execute("INSERT INTO schema_migrations (version, name) VALUES (%s, 'future')", (PG_LATEST_VERSION + 1,))
        conn.commit()
        with pytest.raises(SchemaError, match="newer"):
            migrate_pg(conn)
    with pytest.raises(SchemaError, match="newer"):
        ClinicReader(clinic_url)


def test_reader_is_read_only(clinic_url: str) -> None:
    import psycopg

    with connect(clinic_url) as conn:
        migrate_pg(conn)
    with ClinicReader(clinic_url) as reader, pytest.raises(psycopg.errors.ReadOnlySqlTransaction):
        reader._all("DELETE FROM sessions")


def test_device_profile_is_replicated_newest_first(tmp_path: Path, clinic_url: str) -> None:
    from dataclasses import replace

    from control_core.actuators.profile import DeviceProfile
    from sessions.clinic.uploader import ClinicUploader

    with SessionStore(tmp_path / "db.sqlite3") as store:
        uploader = ClinicUploader(store, clinic_url)
        first = replace(DeviceProfile(), motor_id=7, angle_offset_rad=0.25, direction=-1)
        store.save_device_profile(first)
        assert uploader.run_round(), uploader.status.last_error
        with ClinicReader(clinic_url) as clinic:
            assert clinic.device_profile(store.device_id) == first
            assert clinic.device_profile() == DeviceProfile()
        second = replace(first, motor_id=9)
        store.save_device_profile(second)
        assert uploader.run_round()
        assert uploader.run_round()  # nothing left: the outbox is empty, the clinic keeps the newest
        with ClinicReader(clinic_url) as clinic:
            assert clinic.device_profile(store.device_id) == second
            assert [d["device_id"] for d in clinic.list_devices()] == [store.device_id]
