"""Session store against real database files: migrations, subjects, sessions, deletion."""

from __future__ import annotations

import math
import sqlite3
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from control_core.contract import Event, EventKind
from sessions import (
    DuplicateSubjectError,
    InvalidValueError,
    NotFoundError,
    SchemaError,
    SessionReader,
    SessionStore,
    StoreError,
    SubjectHasSessionsError,
)
from sessions.status import SessionStatus, status_check_sql
from sessions.storage.connection import connect_reader
from sessions.storage.layout import LAYOUT_VERSION, pack_chunk, samples_to_block
from sessions.storage.migrations import LATEST_VERSION, MIGRATIONS, migrate
from sessions.storage.rebuild import STATUSES_V3, STATUSES_V10
from testbed.synthetic import sample_block


def count(path: Path, sql: str, params: tuple[object, ...] = ()) -> int:
    with sqlite3.connect(path) as conn:
        return int(conn.execute(sql, params).fetchone()[0])


# -- migrations ---------------------------------------------------------------------


def test_new_file_gets_folders_wal_and_every_migration(tmp_path: Path) -> None:
    path = tmp_path / "a" / "b" / "orthosis.sqlite3"
    with SessionStore(path) as store:
        assert path.exists()
        assert store.migrations_applied == [m.version for m in MIGRATIONS]
        assert store.pragma("journal_mode") == [("wal",)]
        assert store.pragma("synchronous") == [(1,)]  # NORMAL
        assert store.pragma("foreign_keys") == [(1,)]
        assert store.pragma("user_version") == [(LATEST_VERSION,)]
    with sqlite3.connect(path) as conn:
        versions = [r[0] for r in conn.execute("SELECT version FROM schema_migrations ORDER BY version")]
        assert versions == [m.version for m in MIGRATIONS]
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    with SessionStore(path) as again:
        assert again.migrations_applied == []


def test_older_file_is_migrated_and_keeps_its_data(tmp_path: Path) -> None:
    """A file at version 1 (no plot overview) opens, gains the overview, plots the same."""
    path = tmp_path / "old.sqlite3"
    conn = sqlite3.connect(path, isolation_level=None)
    assert migrate(conn, target=1) == [1]
    conn.execute(
        "INSERT INTO subjects (code, body_mass_kg, height_m, created_at) VALUES ('S01', 60, 1.7, ?)",
        ("2025-01-01T10:00:00.000000+00:00",),
    )
    conn.execute(
        "INSERT INTO sessions (subject_id, config, controller, period_s, status, started_at)"
        " VALUES (1, '{}', 'PID', 0.001, 'completed', '2025-01-01T10:01:00.000000+00:00')"
    )
    block = samples_to_block(sample_block(0, 40_000))
    for index, start in enumerate(range(0, len(block), 1000)):
        chunk = pack_chunk(block[start : start + 1000], 0.001)
        s = chunk.stats
        conn.execute(
            "INSERT INTO samples (session_id, chunk_index, first_tick, n, t0_s, t1_s, layout, err_n,"
            " err_sq_sum_rad2, max_abs_err_rad, max_abs_tau_nm, n_kp_limit, n_ki_limit, n_kd_limit,"
            " data) VALUES (1, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                index, chunk.first_tick, chunk.n, chunk.t0_s, chunk.t1_s, LAYOUT_VERSION, s.err_n,
                s.err_sq_sum_rad2, s.max_abs_err_rad, s.max_abs_tau_nm, s.n_kp_limit, s.n_ki_limit,
                s.n_kd_limit, chunk.data,
            ),
        )  # fmt: skip
    conn.close()
    with pytest.raises(SchemaError, match="older"):
        SessionReader(path)

    with SessionStore(path) as store:
        assert store.migrations_applied == [m.version for m in MIGRATIONS[1:]]
        assert count(path, "SELECT COUNT(*) FROM sample_overview") == 40
        assert store.queries.get_subject_by_code("s01").height_m == 1.7
        # The subject's model history starts with the model it had: anthropometric.
        (model,) = store.queries.subject_models(1)
        assert (model.version, model.provenance, model.plant_overrides) == (1, "anthropometric", {})
        assert store.queries.get_session(1).controller == "PID"
        plot = store.queries.get_samples_decimated(1, points=400)
        assert plot.decimated and len(plot) <= 400
        window = store.queries.get_samples_window(1, 0.0, 40.0)
    assert len(window) == 40_000
    np.testing.assert_array_equal(window["tick"], np.arange(40_000))
    # Every decimated pair holds the true min and max of its tick range.
    q = window["q_rad"]
    for i in range(0, len(plot), 2):
        lo, hi = plot["tick"][i], plot["tick"][i + 1]
        segment = q[lo : hi + 1]
        assert sorted(plot["q_rad"][i : i + 2]) == [segment.min(), segment.max()]


def test_a_file_of_version_9_gains_the_start_statuses_and_keeps_what_refers_to_its_sessions(
    tmp_path: Path,
) -> None:
    path = tmp_path / "v9.sqlite3"
    with SessionStore(path) as store:
        subject = store.create_subject("V9", body_mass_kg=70.0, height_m=1.75)
        session = store.create_session(subject.id, {"controller": "PID"})
        store.append_samples(session, sample_block(0, 1500))
        store.append_events(session, [Event(EventKind.START, 0, 0.0)])
        store.finish_session(session, SessionStatus.COMPLETED, "ok")
        store.save_notes(session, note="steady", borg_cr10=3.0)
    # Back to version 9: its sessions table, with its CHECK, as migration 9 left it.
    with sqlite3.connect(path, isolation_level=None) as conn:
        sql = conn.execute("SELECT sql FROM sqlite_master WHERE name = 'sessions'").fetchone()[0]
        conn.execute("PRAGMA writable_schema = ON")
        conn.execute(
            "UPDATE sqlite_master SET sql = ? WHERE name = 'sessions'",
            (sql.replace(STATUSES_V10, STATUSES_V3),),
        )
        conn.execute("PRAGMA writable_schema = OFF")
        conn.execute("DELETE FROM schema_migrations WHERE version = 10")
        conn.execute("PRAGMA user_version = 9")
    with sqlite3.connect(path) as conn, pytest.raises(sqlite3.IntegrityError, match="CHECK"):
        conn.execute("UPDATE sessions SET status = 'refused'")
    with SessionStore(path) as store:
        assert store.migrations_applied == [10]
        info = store.queries.get_session(session)
        assert (info.status, info.reason, info.summary.n_samples) == (SessionStatus.COMPLETED, "ok", 1500)
        assert [str(e.kind) for e in store.queries.list_events(session)] == ["start"]
        assert store.queries.get_notes(session).note == "steady"
        assert len(store.queries.get_samples_window(session, 0.0, 10.0)) == 1500
        refused = store.create_session(subject.id, {}, starting=True)
        store.finish_session(refused, SessionStatus.REFUSED, "start refused: no motor")
    with sqlite3.connect(path) as conn:
        assert conn.execute("PRAGMA foreign_key_check").fetchall() == []
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
            conn.execute("UPDATE sessions SET status = 'bogus'")


def test_the_newest_status_check_names_every_status() -> None:
    assert status_check_sql() == STATUSES_V10, "a new session status needs a migration of both schemas"


def test_newer_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "new.sqlite3"
    SessionStore(path).close()
    with sqlite3.connect(path) as conn:
        conn.execute(f"PRAGMA user_version = {LATEST_VERSION + 1}")
    with pytest.raises(SchemaError, match="newer"):
        SessionStore(path)
    with pytest.raises(SchemaError, match="newer"):
        SessionReader(path)


def test_missing_file_without_create(tmp_path: Path) -> None:
    with pytest.raises(NotFoundError):
        SessionStore(tmp_path / "nope.sqlite3", create=False)
    with pytest.raises(NotFoundError):
        SessionReader(tmp_path / "nope.sqlite3")
    assert not (tmp_path / "nope.sqlite3").exists()


def test_reader_connections_cannot_write(store: SessionStore) -> None:
    conn = connect_reader(store.path)
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        conn.execute("INSERT INTO subjects (code, created_at) VALUES ('X', 'now')")
    conn.close()


# -- subjects -----------------------------------------------------------------------


def test_subject_crud(store: SessionStore) -> None:
    subject = store.create_subject(" S01 ", body_mass_kg=58.0, height_m=1.72, plant_overrides={"coulomb_nm": 0.4})
    assert subject.code == "S01" and subject.plant_overrides == {"coulomb_nm": 0.4}
    assert subject.created_at.tzinfo is not None
    assert store.queries.get_subject(subject.id) == subject
    assert store.queries.get_subject_by_code("s01") == subject

    with pytest.raises(DuplicateSubjectError):
        store.create_subject("s01")
    other = store.create_subject("S02")
    with pytest.raises(DuplicateSubjectError):
        store.update_subject(other.id, code="S01")

    updated = store.update_subject(subject.id, notes="left knee", body_mass_kg=None)
    assert updated.notes == "left knee" and updated.body_mass_kg is None and updated.height_m == 1.72
    assert [s.code for s in store.queries.list_subjects()] == ["S01", "S02"]
    assert [s.code for s in store.queries.list_subjects(limit=1, offset=1)] == ["S02"]

    store.delete_subject(other.id)
    with pytest.raises(NotFoundError):
        store.queries.get_subject(other.id)
    with pytest.raises(NotFoundError):
        store.update_subject(999, notes="x")
    with pytest.raises(NotFoundError):
        store.delete_subject(999)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"code": ""},
        {"code": "   "},
        {"code": "x" * 65},
        {"code": "S", "body_mass_kg": 5.0},
        {"code": "S", "height_m": 3.0},
    ],
)
def test_subject_values_are_checked(store: SessionStore, kwargs: dict[str, object]) -> None:
    with pytest.raises(InvalidValueError):
        store.create_subject(**kwargs)  # type: ignore[arg-type]


def test_deleting_a_subject_with_sessions_needs_cascade(store: SessionStore) -> None:
    subject = store.create_subject("S01")
    session_id = store.create_session(subject.id, {"controller": "PID"})
    store.append_samples(session_id, sample_block(0, 3000))
    store.append_events(session_id, [Event(EventKind.START, 0, 0.0, "start")])
    with pytest.raises(SubjectHasSessionsError):
        store.delete_subject(subject.id)
    assert store.delete_subject(subject.id, cascade=True) == 1
    for table in ("sessions", "samples", "sample_overview", "events", "subjects"):
        assert count(store.path, f"SELECT COUNT(*) FROM {table}") == 0


# -- sessions -----------------------------------------------------------------------


def test_session_lifecycle(store: SessionStore) -> None:
    subject = store.create_subject("S01")
    with pytest.raises(NotFoundError):
        store.create_session(999, {})
    config = {"controller": "APSMC", "backend": "sim", "trajectory_kind": "sine", "gains": {"kp": 40.0}}
    session_id = store.create_session(subject.id, config, period_s=0.001)
    info = store.queries.get_session(session_id)
    assert info.status is SessionStatus.RUNNING and info.ended_at is None
    assert (info.controller, info.backend, info.trajectory_kind) == ("APSMC", "sim", "sine")
    assert info.config == config and info.subject_code == "S01" and info.software_version

    samples = sample_block(0, 5000)
    assert store.append_samples(session_id, samples) == 5000
    done = store.finish_session(session_id, SessionStatus.COMPLETED, "done", timing={"late_ticks": 0})
    block = samples_to_block(samples)
    err = block[:, 2] - block[:, 3]
    assert done.status is SessionStatus.COMPLETED and done.reason == "done"
    assert done.timing == {"late_ticks": 0} and done.ended_at is not None
    assert done.summary.n_samples == 5000
    assert done.summary.rmse_rad == pytest.approx(math.sqrt(np.mean(err**2)), rel=1e-12)
    assert done.summary.max_abs_error_rad == pytest.approx(np.abs(err).max(), rel=1e-12)
    assert done.summary.max_abs_torque_nm == pytest.approx(np.abs(block[:, 5]).max(), rel=1e-12)
    kp_ticks = int(np.count_nonzero(block[:, 11].astype(int) & 2))
    assert done.summary.kp_limit_s == pytest.approx(kp_ticks * 0.001) and kp_ticks > 0
    assert done.duration_s == pytest.approx(5.0)

    with pytest.raises(StoreError, match="already completed"):
        store.finish_session(session_id, SessionStatus.STOPPED)
    with pytest.raises(InvalidValueError):
        store.finish_session(session_id, SessionStatus.RUNNING)
    with pytest.raises(NotFoundError):
        store.finish_session(999, SessionStatus.STOPPED)
    with pytest.raises(NotFoundError):
        store.queries.get_session(999)
    with pytest.raises(NotFoundError):
        store.queries.list_events(999)
    with pytest.raises(NotFoundError):
        store.queries.get_samples_decimated(999)


def test_list_sessions_filters_and_pages(store: SessionStore) -> None:
    a = store.create_subject("A").id
    b = store.create_subject("B").id
    base = datetime(2025, 3, 1, 9, 0, tzinfo=UTC)
    plan = [  # (subject, controller, final status)
        (a, "PID", SessionStatus.COMPLETED),
        (a, "APSMC", SessionStatus.STOPPED),
        (b, "PID", SessionStatus.FAULTED),
        (b, "APSMC", SessionStatus.COMPLETED),
        (a, "APSMC", None),
        (b, "PSMC", SessionStatus.COMPLETED),
        (a, "PID", SessionStatus.COMPLETED),
    ]
    ids = []
    for day, (subject_id, controller, status) in enumerate(plan):
        session_id = store.create_session(subject_id, {}, controller=controller, started_at=base + timedelta(days=day))
        if status is not None:
            store.finish_session(session_id, status)
        ids.append(session_id)

    def listed(**filters: object) -> list[int]:
        return [s.id for s in store.queries.list_sessions(**filters)]  # type: ignore[arg-type]

    assert listed() == ids[::-1]
    assert listed(subject_id=a) == [ids[6], ids[4], ids[1], ids[0]]
    assert listed(status="completed") == [ids[6], ids[5], ids[3], ids[0]]
    assert listed(status=SessionStatus.RUNNING) == [ids[4]]
    assert listed(controller="APSMC", subject_id=b) == [ids[3]]
    assert listed(since=base + timedelta(days=2), until=base + timedelta(days=4)) == [ids[3], ids[2]]
    assert listed(since="2025-03-06T00:00:00+00:00") == [ids[6], ids[5]]
    assert listed(limit=3) == [ids[6], ids[5], ids[4]]
    assert listed(limit=3, offset=3) == [ids[3], ids[2], ids[1]]
    assert listed(limit=3, offset=6) == [ids[0]]
    assert store.queries.count_sessions(subject_id=a) == 4
    with pytest.raises(InvalidValueError):
        listed(status="nonsense")


def test_delete_session_removes_samples_and_events(store: SessionStore) -> None:
    keep = store.create_session(None, {})
    gone = store.create_session(None, {})
    for session_id in (keep, gone):
        store.append_samples(session_id, sample_block(0, 20_000))
        store.append_events(session_id, [Event(EventKind.START, 0, 0.0)])
        store.finish_session(session_id, SessionStatus.COMPLETED)
    pages_before = store.pragma("page_count")[0][0]
    store.delete_session(gone)
    with pytest.raises(NotFoundError):
        store.queries.get_session(gone)
    with pytest.raises(NotFoundError):
        store.delete_session(gone)
    for table in ("samples", "sample_overview", "events"):
        assert count(store.path, f"SELECT COUNT(*) FROM {table} WHERE session_id = ?", (gone,)) == 0
        assert count(store.path, f"SELECT COUNT(*) FROM {table} WHERE session_id = ?", (keep,)) > 0
    assert store.pragma("page_count")[0][0] < pages_before  # incremental vacuum gave pages back
    assert len(store.queries.get_samples_window(keep, 0.0, 100.0)) == 20_000


def test_mark_unfinished_aborted_keeps_samples_and_summarises(store: SessionStore) -> None:
    running = store.create_session(None, {"controller": "PID"})
    finished = store.create_session(None, {})
    store.finish_session(finished, SessionStatus.COMPLETED, "ok")
    samples = sample_block(0, 2500)
    store.append_samples(running, samples)
    live = store.create_session(None, {})
    store.claim_recording(live)  # a recorder of this process is writing it

    assert store.mark_unfinished_aborted() == [running]
    info = store.queries.get_session(running)
    assert info.status is SessionStatus.ABORTED and "running at startup" in info.reason
    assert info.summary.n_samples == 2500 and info.duration_s == pytest.approx(2.5)
    assert info.ended_at is not None and info.ended_at >= info.started_at
    block = samples_to_block(samples)
    assert info.summary.rmse_rad == pytest.approx(math.sqrt(np.mean((block[:, 2] - block[:, 3]) ** 2)))
    assert len(store.queries.get_samples_window(running, 0.0, 10.0)) == 2500
    assert store.queries.get_session(finished).reason == "ok"
    assert store.queries.get_session(live).status is SessionStatus.RUNNING
    store.release_recording(live)
    assert store.mark_unfinished_aborted() == [live]


def test_a_start_writes_its_row_once_starting_then_running(store: SessionStore) -> None:
    session = store.create_session(None, {}, starting=True)
    assert store.queries.get_session(session).status is SessionStatus.STARTING
    assert store.mark_running(session) is True
    assert store.queries.get_session(session).status is SessionStatus.RUNNING
    assert store.mark_running(session) is False  # once
    store.finish_session(session, SessionStatus.ESTOPPED, "e-stop")
    assert store.mark_running(session) is False  # a closed row stays closed
    assert store.queries.get_session(session).status is SessionStatus.ESTOPPED
    with pytest.raises(InvalidValueError, match="starting"):
        store.finish_session(store.create_session(None, {}), SessionStatus.STARTING)
    with pytest.raises(NotFoundError):
        store.mark_running(9999)


def test_a_start_left_starting_by_a_dead_process_is_marked_aborted(store: SessionStore) -> None:
    session = store.create_session(None, {}, starting=True)
    assert store.mark_unfinished_aborted() == [session]
    assert store.queries.get_session(session).status is SessionStatus.ABORTED
