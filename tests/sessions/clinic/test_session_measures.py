"""A session's progress measures travel with it: the station reads the device's, not every sample."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from sessions.clinic.connection import connect
from sessions.clinic.reader import ClinicReader
from tests.support.clinic import Device, record_sessions


def station_metrics(clinic_url: str, session_uuid: str) -> tuple[int, dict[str, object]]:
    """The station's id of the session and its measures as the station gives them."""
    with ClinicReader(clinic_url) as reader:
        (session,) = [s for s in reader.list_sessions(limit=1000) if str(s.uuid) == session_uuid]
        return session.id, reader.session_metrics(session.id).to_dict()


def test_the_station_gives_the_measures_the_device_stored(devices: tuple[Device, Device], clinic_url: str) -> None:
    a, _ = devices
    subject = a.store.create_subject("M-1", body_mass_kg=70.0, height_m=1.7)
    (session_uuid,) = record_sessions(a.store, subject.id, 1, 3_000)
    a.sync()
    (local,) = a.store.queries.list_sessions(limit=10)
    on_device = a.store.queries.session_metrics(local.id).to_dict()
    assert on_device["exercise_samples"] == 3_000
    clinic_id, on_station = station_metrics(clinic_url, session_uuid)
    assert on_station == on_device
    # What the station gives is the row that came with the session, not a computation:
    # a changed row is what it shows.
    with connect(clinic_url) as pg:
        pg.execute("UPDATE session_metrics SET exercise_samples = 7 WHERE session_id = %s", (clinic_id,))
        pg.commit()
    assert station_metrics(clinic_url, session_uuid)[1]["exercise_samples"] == 7


def test_a_session_sent_without_measures_has_them_computed_from_its_samples(
    devices: tuple[Device, Device], clinic_url: str, tmp_path: Path
) -> None:
    a, _ = devices
    subject = a.store.create_subject("M-2", body_mass_kg=70.0, height_m=1.7)
    (session_uuid,) = record_sessions(a.store, subject.id, 1, 2_000)
    (local,) = a.store.queries.list_sessions(limit=10)
    expected = a.store.queries.session_metrics(local.id).to_dict()
    # As a session closed before the device stored measures: no row to send.
    with sqlite3.connect(tmp_path / "a" / "orthosis.sqlite3") as conn:
        conn.execute("DELETE FROM session_metrics")
    a.sync()
    with connect(clinic_url) as pg:
        assert pg.execute("SELECT COUNT(*) FROM session_metrics").fetchone()[0] == 0
    assert station_metrics(clinic_url, session_uuid)[1] == expected
