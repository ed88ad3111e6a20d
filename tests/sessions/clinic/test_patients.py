"""Patients shared by two devices through a real PostgreSQL: per-field merge, history, conflicts."""

from __future__ import annotations

import pytest

from sessions.clinic.connection import connect
from sessions.clinic.reader import ClinicReader
from sessions.clinic.station import clinic_conflicts, resolve_clinic_conflict
from sessions.errors import DuplicateSubjectError
from sessions.plant_models import IdentificationStatus
from testbed.clinic_sync import Copy, patient_copy
from tests.support.clinic import Device, record_sessions


def test_offline_edits_of_different_fields_are_both_kept(devices: tuple[Device, Device], clinic_url: str) -> None:
    a, b = devices
    subject = a.store.create_subject("P-1", body_mass_kg=70.0, height_m=1.7)
    a.sync()
    b.sync()
    b_id = b.store.queries.get_subject_by_code("P-1").id
    a.store.update_subject(subject.id, body_mass_kg=68.5)  # both offline
    b.store.update_subject(b_id, notes="left knee stiff")
    for device in (a, b, a):
        device.sync()
    for device in (a, b):
        record = device.subject("P-1")
        assert (record["body_mass_kg"], record["notes"], record["height_m"]) == (68.5, "left knee stiff", 1.7)
    with ClinicReader(clinic_url) as clinic:
        assert clinic.get_subject_by_code("p-1").notes == "left knee stiff"


def test_same_field_last_edit_wins_and_the_earlier_is_kept(devices: tuple[Device, Device], clinic_url: str) -> None:
    a, b = devices
    subject = a.store.create_subject("P-2", body_mass_kg=80.0, height_m=1.8)
    a.sync()
    b.sync()
    a.store.update_subject(subject.id, body_mass_kg=79.0)  # earlier
    b.store.update_subject(b.store.queries.get_subject_by_code("P-2").id, body_mass_kg=78.0)  # later
    b.sync()
    a.sync()  # the earlier edit arrives last: it must not win
    b.sync()
    assert a.subject("P-2")["body_mass_kg"] == b.subject("P-2")["body_mass_kg"] == 78.0
    with connect(clinic_url) as pg:
        history = pg.execute(
            "SELECT value::text, device_id FROM subject_history WHERE field = 'body_mass_kg' ORDER BY edited_at"
        ).fetchall()
    assert [float(v) for v, _ in history] == [80.0, 79.0, 78.0]
    assert [d for _, d in history] == [a.store.device_id, a.store.device_id, b.store.device_id]


def test_same_code_created_offline_is_a_conflict_until_merged(devices: tuple[Device, Device], clinic_url: str) -> None:
    a, b = devices
    on_a = a.store.create_subject("P-3", body_mass_kg=60.0, height_m=1.6)
    on_b = b.store.create_subject("p-3", body_mass_kg=61.0, height_m=1.6)
    record_sessions(a.store, on_a.id, 1, 2_000)
    record_sessions(b.store, on_b.id, 2, 2_000)
    a.sync()
    b.sync()
    a.sync()
    conflicts = clinic_conflicts(clinic_url)
    assert [(c["uuid"], c["other"]["uuid"]) for c in conflicts] == [(on_b.uuid, on_a.uuid)]
    # Never merged silently: each device keeps its own record, the other's is left aside.
    assert a.uploader.status.deferred_subjects == 1 and b.uploader.status.deferred_subjects == 1
    assert a.subject("P-3")["uuid"] == on_a.uuid and b.subject("P-3")["uuid"] == on_b.uuid

    resolve_clinic_conflict(clinic_url, str(on_b.uuid), "merge", None)
    record_sessions(b.store, on_b.id, 1, 2_000)  # recorded before B learns of the merge
    for device in (b, a, b):
        device.sync()
    assert clinic_conflicts(clinic_url) == []
    for device in (a, b):
        subjects = [s for s in device.store.queries.list_subjects() if s.code.lower() == "p-3"]
        assert [s.uuid for s in subjects] == [on_a.uuid]
    assert b.store.queries.count_sessions(subject_id=b.store.queries.get_subject_by_code("P-3").id) == 3
    with ClinicReader(clinic_url) as clinic:
        merged = clinic.get_subject_by_code("P-3")
        assert merged.uuid == on_a.uuid
        assert clinic.count_sessions(subject_id=merged.id) == 4
        assert len(clinic.list_subjects()) == 1


def test_conflict_resolved_by_renaming(devices: tuple[Device, Device], clinic_url: str) -> None:
    a, b = devices
    a.store.create_subject("P-4", body_mass_kg=60.0, height_m=1.6)
    on_b = b.store.create_subject("P-4", body_mass_kg=90.0, height_m=1.9)
    a.sync()
    b.sync()
    with pytest.raises(DuplicateSubjectError):
        resolve_clinic_conflict(clinic_url, str(on_b.uuid), "rename", "p-4")
    resolve_clinic_conflict(clinic_url, str(on_b.uuid), "rename", "P-5")
    for device in (a, b, a):
        device.sync()
    for device in (a, b):
        assert device.subject("P-5")["body_mass_kg"] == 90.0 and device.subject("P-4")["body_mass_kg"] == 60.0
        assert device.uploader.status.deferred_subjects == 0
    assert clinic_conflicts(clinic_url) == []


def patients_of(device: Device) -> Copy:
    return patient_copy(device.store.queries)


def test_a_merge_gives_every_copy_the_kept_record(devices: tuple[Device, Device], clinic_url: str) -> None:
    """The record merged away loses its values everywhere, also on the device that created it later."""
    a, b = devices
    a.store.create_subject("DUP1", body_mass_kg=50.0, height_m=1.6, notes="from A")
    on_b = b.store.create_subject("DUP1", body_mass_kg=90.0, height_m=1.9, notes="from B")  # later
    for device in (a, b, a):
        device.sync()
    resolve_clinic_conflict(clinic_url, str(on_b.uuid), "merge", None)
    for device in (b, a, b):
        device.sync()
    assert patients_of(a) == patients_of(b)
    kept = b.subject("DUP1")
    assert (kept["body_mass_kg"], kept["height_m"], kept["notes"]) == (50.0, 1.6, "from A")


def test_a_conflict_ends_when_the_other_record_gives_up_the_code(
    devices: tuple[Device, Device], clinic_url: str
) -> None:
    """The first record renamed (then merged away) frees its code for the one waiting on it."""
    a, b = devices
    first = a.store.create_subject("P3", body_mass_kg=50.0, height_m=1.7)
    b.sync()
    a.sync()  # a's P3 is in the clinic; b has not seen it
    b.store.create_subject("p2", body_mass_kg=60.0, height_m=1.7)
    waiting = b.store.create_subject("P3", body_mass_kg=70.0, height_m=1.7)
    a.store.update_subject(first.id, code="P2")
    b.sync()  # b's P3 waits on a's; b's p2 is in the clinic
    a.sync()  # a's record leaves P3 for P2, which b's p2 holds
    assert [(c["uuid"], c["other"]["uuid"]) for c in clinic_conflicts(clinic_url)] == [
        (first.uuid, b.subject("p2")["uuid"])
    ]
    resolve_clinic_conflict(clinic_url, str(first.uuid), "merge", None)
    for device in (a, b, a, b):
        device.sync()
    assert clinic_conflicts(clinic_url) == []
    assert patients_of(a) == patients_of(b)
    assert sorted(patients_of(a)) == sorted([str(waiting.uuid), str(b.subject("p2")["uuid"])])
    assert a.subject("P3")["body_mass_kg"] == 70.0


def test_a_model_accepted_on_one_device_is_the_patients_model_on_every_device(
    devices: tuple[Device, Device], clinic_url: str
) -> None:
    """The identified model reaches the other device's controller and its model history says where from."""
    a, b = devices
    subject = a.store.create_subject("MOD1", body_mass_kg=70.0, height_m=1.75)
    a.sync()
    b.sync()
    record_sessions(a.store, subject.id, 1, 2_000)
    (session,) = a.store.queries.list_sessions(subject_id=subject.id)
    session_id = session.id
    run = a.store.start_identification(session_id, {"reflex": False})
    a.store.finish_identification(run.id, IdentificationStatus.DONE, result={"fit": "ok"})
    identified = {"stiffness_nm_rad": 3.1, "coulomb_nm": 0.5}
    a.store.accept_identification(run.id, identified, "identified from a pendulum test")
    a.sync()
    b.sync()
    on_b = b.store.queries.get_subject_by_code("MOD1")
    assert on_b.plant_overrides == identified  # what b's controller plans with
    current = b.store.queries.current_model(on_b.id)
    assert (current.plant_overrides, current.version) == (identified, 2)
    assert current.provenance.startswith(f"from the clinic: set on device {a.store.device_id[:8]} on ")
    with ClinicReader(clinic_url) as clinic:
        in_clinic = clinic.get_subject_by_code("MOD1")
        assert in_clinic.plant_overrides == identified
        # The station shows what the device measured: the identification and both model versions, once each.
        (fit,) = clinic.list_identifications(subject_id=in_clinic.id)
        assert (fit.status, fit.result, fit.options) == ("done", {"fit": "ok"}, {"reflex": False})
        assert clinic.list_identifications(session_id=fit.session_id) == [fit]
        versions = clinic.subject_models(in_clinic.id)
        assert [(m.version, m.provenance, m.plant_overrides) for m in versions] == [
            (1, "anthropometric", {}),
            (2, "identified from a pendulum test", identified),
        ]
        assert versions[1].identification_id == fit.id and fit.accepted_model_id == versions[1].id
        assert clinic.current_model(in_clinic.id) == versions[1]
    for device in (a, b):
        device.sync()
    with ClinicReader(clinic_url) as clinic:
        assert len(clinic.subject_models(in_clinic.id)) == 2  # b's pulled copies are not sent back
