"""Session notes and protocols shared through a real PostgreSQL: upload, merge per field, pull back."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from sessions import SessionStore
from sessions.clinic.connection import connect
from sessions.clinic.reader import ClinicReader
from sessions.clinic.station import StationStore, resolve_clinic_conflict
from sessions.clinic.uploader import ClinicUploader
from sessions.storage.connection import connect_writer
from sessions.storage.migrations import migrate
from sessions.storage.shared_tables import NOTES, PROTOCOLS
from tests.support.clinic import Device, record_sessions

SETTINGS = {"controller": {"name": "APSMC"}, "trajectory": {"kind": "hold", "angle_rad": -0.8, "duration_s": 5}}


def clinic_rows(clinic_url: str, sql: str) -> list[tuple[object, ...]]:
    with connect(clinic_url) as pg:
        return [tuple(r) for r in pg.execute(sql).fetchall()]


def clinic_session_id(clinic_url: str, session_uuid: str) -> int:
    (row,) = clinic_rows(clinic_url, f"SELECT id FROM sessions WHERE uuid = '{session_uuid}'")
    return int(str(row[0]))


def local_session_id(store: SessionStore, session_uuid: str) -> int:
    (found,) = [s.id for s in store.queries.list_sessions(limit=1000) if s.uuid == session_uuid]
    return found


def requeue(store_path: Path, spec_kind: str, edits_table: str) -> int:
    """Put every edit of a table back in the outbox, as after a crash before the outbox update."""
    with sqlite3.connect(store_path) as conn:
        conn.execute(
            f"INSERT INTO outbox (kind, ref, queued_at) SELECT ?, edit_uuid, edited_at FROM {edits_table}"
            " WHERE true ON CONFLICT DO NOTHING",
            (spec_kind,),
        )
        return int(conn.execute("SELECT COUNT(*) FROM outbox WHERE kind = ?", (spec_kind,)).fetchone()[0])


def test_a_note_written_before_its_session_was_uploaded_reaches_the_station(
    devices: tuple[Device, Device], clinic_url: str
) -> None:
    a, b = devices
    subject = a.store.create_subject("N-1", body_mass_kg=70.0, height_m=1.7)
    session_id = a.store.create_session(subject.id, {}, controller="APSMC")  # still running: not queued
    a.store.save_notes(session_id, note="tolerated well", borg_cr10=4.5, pain_nrs=2, therapist_initials="AB")
    a.sync()
    session_uuid = str(a.store.queries.get_session(session_id).uuid)
    assert clinic_rows(clinic_url, f"SELECT note FROM session_notes WHERE uuid = '{session_uuid}'") == [
        ("tolerated well",)
    ]
    assert clinic_rows(clinic_url, "SELECT COUNT(*) FROM sessions") == [(0,)]
    a.store.finish_session(session_id, "completed", "done")
    a.sync()
    b.sync()  # B has no such session: it skips the note
    assert b.uploader.status.deferred == {"subjects": 0, "protocols": 0, "session_notes": 0}
    with ClinicReader(clinic_url) as clinic:
        notes = clinic.get_notes(clinic_session_id(clinic_url, session_uuid))
        assert (notes.note, notes.borg_cr10, notes.pain_nrs, notes.therapist_initials) == (
            "tolerated well",
            4.5,
            2,
            "AB",
        )
        assert notes.updated_at is not None
        (entry,) = clinic.progress(clinic.get_subject_by_code("N-1").id)
        assert entry.notes.note == "tolerated well"

    # Sent again (a crash between the clinic's commit and the outbox update): nothing doubles.
    history = clinic_rows(clinic_url, "SELECT COUNT(*) FROM session_note_history")
    assert history == [(4,)]
    assert requeue(a.store.path, NOTES.kind, NOTES.local_edits) == 4
    a.sync()
    assert clinic_rows(clinic_url, "SELECT COUNT(*) FROM session_note_history") == history
    assert clinic_rows(clinic_url, "SELECT COUNT(*) FROM session_notes") == [(1,)]
    assert a.store.queries.get_notes(session_id).note == "tolerated well"


def test_a_note_edited_at_the_station_comes_back_to_its_device(devices: tuple[Device, Device], clinic_url: str) -> None:
    a, _ = devices
    subject = a.store.create_subject("N-2", body_mass_kg=70.0, height_m=1.7)
    (session_uuid,) = record_sessions(a.store, subject.id, 1, 500)
    local_id = local_session_id(a.store, session_uuid)
    a.store.save_notes(local_id, note="first note", borg_cr10=3.0, pain_nrs=1, therapist_initials="AB")
    a.sync()
    station = StationStore(clinic_url)
    try:
        clinic_id = clinic_session_id(clinic_url, session_uuid)
        saved = station.save_notes(clinic_id, note="first note", borg_cr10=3.0, pain_nrs=5, therapist_initials="CD")
        assert (saved.pain_nrs, saved.therapist_initials) == (5, "CD")
    finally:
        station.close()
    a.sync()
    back = a.store.queries.get_notes(local_id)
    assert (back.note, back.borg_cr10, back.pain_nrs, back.therapist_initials) == ("first note", 3.0, 5, "CD")
    assert a.store.queries.outbox_counts().get(NOTES.kind, 0) == 0  # pulled, not queued again
    devices_of_pain = clinic_rows(
        clinic_url, "SELECT device_id FROM session_note_history WHERE field = 'pain_nrs' ORDER BY edited_at"
    )
    assert devices_of_pain == [(a.store.device_id,), ("station",)]


def test_offline_edits_of_one_note_field_last_wins_the_earlier_kept(
    devices: tuple[Device, Device], clinic_url: str
) -> None:
    a, _ = devices
    subject = a.store.create_subject("N-3", body_mass_kg=70.0, height_m=1.7)
    (session_uuid,) = record_sessions(a.store, subject.id, 1, 500)
    local_id = local_session_id(a.store, session_uuid)
    a.sync()
    # The device, offline, edits the note and the effort; later the station edits the note.
    a.store.save_notes(local_id, note="device's note", borg_cr10=6.0)
    station = StationStore(clinic_url)
    try:
        station.save_notes(clinic_session_id(clinic_url, session_uuid), note="station's note")
        a.sync()  # the earlier edit arrives last: it must not win
        shown = station.queries.get_notes(clinic_session_id(clinic_url, session_uuid))
    finally:
        station.close()
    assert (shown.note, shown.borg_cr10) == ("station's note", 6.0)
    local = a.store.queries.get_notes(local_id)
    assert (local.note, local.borg_cr10) == ("station's note", 6.0)
    history = clinic_rows(
        clinic_url, "SELECT value #>> '{}', device_id FROM session_note_history WHERE field = 'note' ORDER BY edited_at"
    )
    assert history == [("device's note", a.store.device_id), ("station's note", "station")]


def test_a_protocol_made_on_one_device_appears_on_the_other(devices: tuple[Device, Device], clinic_url: str) -> None:
    a, b = devices
    subject = a.store.create_subject("N-4", body_mass_kg=70.0, height_m=1.7)
    own = a.store.create_protocol("Hold 5 s", SETTINGS, subject_id=subject.id, description="after surgery")
    shared = a.store.create_protocol("Warm-up", SETTINGS)
    a.sync()
    b.sync()
    on_b = b.store.queries.get_subject_by_code("N-4")
    (copy,) = b.store.queries.list_protocols(subject_id=on_b.id, shared=False)
    assert (copy.uuid, copy.name, copy.description, copy.settings) == (own.uuid, "Hold 5 s", "after surgery", SETTINGS)
    assert [p.uuid for p in b.store.queries.list_protocols()] == [shared.uuid]

    # Both offline: B renames it, A changes its description; both edits are kept.
    b.store.update_protocol(copy.id, name="Hold 6 s")
    a.store.update_protocol(own.id, description="week 2")
    for device in (a, b, a):
        device.sync()
    for device, patient in ((a, subject.id), (b, on_b.id)):
        (merged,) = device.store.queries.list_protocols(subject_id=patient, shared=False)
        assert (merged.name, merged.description) == ("Hold 6 s", "week 2")
    with ClinicReader(clinic_url) as clinic:
        in_clinic = clinic.get_subject_by_code("N-4")
        (seen,) = clinic.list_protocols(subject_id=in_clinic.id, shared=False)
        assert (seen.uuid, seen.name, seen.subject_id, seen.settings) == (own.uuid, "Hold 6 s", in_clinic.id, SETTINGS)

    # Deleted on B: it leaves A too; the clinic keeps it, hidden.
    b.store.delete_protocol(b.store.queries.list_protocols()[0].id)
    for device in (b, a):
        device.sync()
    assert a.store.queries.list_protocols() == []
    with ClinicReader(clinic_url) as clinic:
        assert clinic.list_protocols() == []
    assert clinic_rows(clinic_url, "SELECT COUNT(*) FROM protocols") == [(2,)]

    # Sent again: nothing doubles, on either side.
    history = clinic_rows(clinic_url, "SELECT COUNT(*) FROM protocol_history")
    requeue(a.store.path, PROTOCOLS.kind, PROTOCOLS.local_edits)
    for device in (a, b):
        device.sync()
    assert clinic_rows(clinic_url, "SELECT COUNT(*) FROM protocol_history") == history
    assert [p.uuid for p in b.store.queries.list_protocols(subject_id=on_b.id)] == [own.uuid]


def test_an_old_file_queues_its_notes_and_protocols(
    tmp_path: Path, devices: tuple[Device, Device], clinic_url: str
) -> None:
    path = tmp_path / "old.sqlite3"
    conn = connect_writer(path)
    migrate(conn, target=5)  # notes and protocols, no clinic yet
    conn.execute(
        "INSERT INTO sessions (period_s, status, started_at)"
        " VALUES (0.001, 'completed', '2025-01-01T10:00:00.000000+00:00')"
    )
    conn.execute(
        "INSERT INTO session_notes (session_id, note, pain_nrs, updated_at)"
        " VALUES (1, 'old note', 3, '2025-01-01T11:00:00.000000+00:00')"
    )
    conn.execute(
        "INSERT INTO protocols (name, settings, created_at, updated_at)"
        " VALUES ('Old', '{}', '2025-01-01T09:00:00.000000+00:00', '2025-01-01T09:00:00.000000+00:00')"
    )
    conn.commit()
    conn.close()
    _, b = devices
    with SessionStore(path) as store:
        (protocol,) = store.queries.list_protocols()
        assert protocol.uuid
        counts = store.queries.outbox_counts()
        assert counts[NOTES.kind] == 4 and counts[PROTOCOLS.kind] == 5
        Device(store, ClinicUploader(store, clinic_url)).sync()
        assert store.queries.outbox_counts() == {}
    b.sync()
    assert [p.uuid for p in b.store.queries.list_protocols()] == [protocol.uuid]
    with ClinicReader(clinic_url) as clinic:
        (session,) = clinic.list_sessions()
        assert (clinic.get_notes(session.id).note, clinic.get_notes(session.id).pain_nrs) == ("old note", 3)


def test_protocols_follow_a_patient_merged_into_another(devices: tuple[Device, Device], clinic_url: str) -> None:
    a, b = devices
    a.store.create_subject("N-5", body_mass_kg=60.0, height_m=1.6)
    on_b = b.store.create_subject("n-5", body_mass_kg=61.0, height_m=1.6)  # the same code, offline
    made = b.store.create_protocol("B's own", SETTINGS, subject_id=on_b.id)
    for device in (a, b, a):
        device.sync()
    assert a.uploader.status.deferred == {"subjects": 1, "protocols": 1, "session_notes": 0}
    resolve_clinic_conflict(clinic_url, str(on_b.uuid), "merge", None)
    for device in (b, a):
        device.sync()
    for device in (a, b):
        patient = device.store.queries.get_subject_by_code("N-5")
        assert [p.uuid for p in device.store.queries.list_protocols(subject_id=patient.id, shared=False)] == [made.uuid]
        assert device.uploader.status.deferred == {"subjects": 0, "protocols": 0, "session_notes": 0}
    with ClinicReader(clinic_url) as clinic:
        patient = clinic.get_subject_by_code("N-5")
        assert [p.uuid for p in clinic.list_protocols(subject_id=patient.id, shared=False)] == [made.uuid]


def test_a_session_deleted_before_its_upload_takes_its_note_out_of_the_clinic(
    devices: tuple[Device, Device], clinic_url: str
) -> None:
    """Its note had gone up alone (notes may precede their session); the session never will."""
    a, _ = devices
    subject = a.store.create_subject("N-9", body_mass_kg=70.0, height_m=1.7)
    kept, dropped = (a.store.create_session(subject.id, {}, controller="APSMC") for _ in range(2))
    for session_id in (kept, dropped):
        a.store.save_notes(session_id, note=f"note of {session_id}", pain_nrs=2, therapist_initials="AB")
    a.sync()
    dropped_uuid = str(a.store.queries.get_session(dropped).uuid)
    assert clinic_rows(clinic_url, "SELECT COUNT(*) FROM session_notes") == [(2,)]
    for session_id in (kept, dropped):
        a.store.finish_session(session_id, "completed", "done")
    a.store.save_notes(dropped, note="edited, not sent yet", pain_nrs=3, therapist_initials="AB")
    a.store.delete_session(dropped)
    a.sync()
    where = f"WHERE uuid = '{dropped_uuid}'"
    assert clinic_rows(clinic_url, f"SELECT COUNT(*) FROM session_notes {where}") == [(0,)]
    assert clinic_rows(
        clinic_url, f"SELECT COUNT(*) FROM session_note_history WHERE record_uuid = '{dropped_uuid}'"
    ) == [(0,)]
    assert clinic_rows(clinic_url, "SELECT COUNT(*) FROM sessions") == [(1,)]
    assert clinic_rows(clinic_url, "SELECT note FROM session_notes") == [(f"note of {kept}",)]
    assert a.store.queries.outbox_counts() == {}


def test_a_refused_start_reaches_the_clinic_as_refused_and_is_no_progress(
    devices: tuple[Device, Device], clinic_url: str
) -> None:
    a, _ = devices
    subject = a.store.create_subject("R-1", body_mass_kg=70.0, height_m=1.7)
    done = a.store.create_session(subject.id, {}, controller="APSMC")
    a.store.finish_session(done, "completed", "done")
    refused = a.store.create_session(subject.id, {}, controller="APSMC", starting=True)
    a.store.finish_session(refused, "refused", "start refused: the knee is outside the range of motion")
    a.sync()
    refused_uuid = str(a.store.queries.get_session(refused).uuid)
    assert clinic_rows(clinic_url, f"SELECT status, reason FROM sessions WHERE uuid = '{refused_uuid}'") == [
        ("refused", "start refused: the knee is outside the range of motion")
    ]
    with ClinicReader(clinic_url) as clinic:
        listed = clinic.list_sessions(subject_id=clinic.get_subject_by_code("R-1").id)
        assert sorted(str(s.status) for s in listed) == ["completed", "refused"]
        (entry,) = clinic.progress(clinic.get_subject_by_code("R-1").id)
        assert str(entry.session.status) == "completed"
    assert [str(e.session.status) for e in a.store.queries.progress(subject.id)] == ["completed"]
