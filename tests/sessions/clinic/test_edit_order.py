"""Edits of one field ordered without trusting the devices' clocks (real PostgreSQL, clocks set apart)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from datetime import datetime, timedelta
from pathlib import Path

import pytest

from sessions import SessionStore
from sessions.clinic.connection import connect
from sessions.clinic.station import StationStore
from sessions.clinic.uploader import ClinicUploader
from sessions.storage.values import utc_now
from testbed.clinic_sync import SkewedClock
from tests.support.clinic import Device

TEN_MINUTES = timedelta(minutes=10)


@pytest.fixture
def ahead_and_behind(tmp_path: Path, clinic_url: str) -> Iterator[tuple[Device, Device, SkewedClock, SkewedClock]]:
    """Device ``a`` with its clock 10 minutes ahead, ``b`` 10 minutes behind."""
    clocks = [SkewedClock(TEN_MINUTES), SkewedClock(-TEN_MINUTES)]
    stores = [SessionStore(tmp_path / n / "orthosis.sqlite3", clock=c) for n, c in zip("ab", clocks, strict=True)]
    a, b = (Device(s, ClinicUploader(s, clinic_url)) for s in stores)
    yield a, b, clocks[0], clocks[1]
    for store in stores:
        store.close()


def mass_history(clinic_url: str) -> list[tuple[float, datetime]]:
    with connect(clinic_url) as pg:
        rows = pg.execute(
            "SELECT value::text, edited_at FROM subject_history WHERE field = 'body_mass_kg' ORDER BY edited_at"
        ).fetchall()
    return [(float(v), t) for v, t in rows]


def test_a_clock_ahead_does_not_win_against_a_later_edit(
    ahead_and_behind: tuple[Device, Device, SkewedClock, SkewedClock], clinic_url: str
) -> None:
    a, b, _, _ = ahead_and_behind
    a.sync()  # both have met the clinic: their offsets are measured
    b.sync()
    subject = a.store.create_subject("P-10", body_mass_kg=70.0, height_m=1.7)
    a.sync()
    b.sync()
    assert a.uploader.status.clock_offset_s == pytest.approx(-600, abs=5)
    assert b.uploader.status.clock_offset_s == pytest.approx(600, abs=5)
    a.store.update_subject(subject.id, body_mass_kg=71.0)  # both offline from here
    time.sleep(0.01)
    b.store.update_subject(b.store.queries.get_subject_by_code("P-10").id, body_mass_kg=72.0)  # later, really
    for device in (b, a, b):
        device.sync()
    assert a.subject("P-10")["body_mass_kg"] == b.subject("P-10")["body_mass_kg"] == 72.0
    history = mass_history(clinic_url)
    assert [v for v, _ in history] == [70.0, 71.0, 72.0]
    assert all(abs(t - utc_now()) < timedelta(minutes=1) for _, t in history)  # in the clinic's time


def test_an_edit_made_after_seeing_another_comes_after_it_when_the_clock_jumped_back(
    ahead_and_behind: tuple[Device, Device, SkewedClock, SkewedClock], clinic_url: str
) -> None:
    a, b, _, b_clock = ahead_and_behind
    a.sync()
    subject = a.store.create_subject("P-11", body_mass_kg=70.0, height_m=1.7)
    a.store.update_subject(subject.id, body_mass_kg=75.0)
    a.sync()
    b.sync()  # b has seen 75 kg, then its clock is set back an hour before it edits
    b_clock.skew -= timedelta(hours=1)
    b.store.update_subject(b.store.queries.get_subject_by_code("P-11").id, body_mass_kg=74.0)
    for device in (b, a):
        device.sync()
    assert a.subject("P-11")["body_mass_kg"] == b.subject("P-11")["body_mass_kg"] == 74.0
    assert [v for v, _ in mass_history(clinic_url)] == [70.0, 75.0, 74.0]


def test_a_station_edit_after_a_device_edit_wins_whatever_the_device_clock_said(
    ahead_and_behind: tuple[Device, Device, SkewedClock, SkewedClock], clinic_url: str
) -> None:
    a, _, _, _ = ahead_and_behind
    subject = a.store.create_subject("P-12", body_mass_kg=70.0, height_m=1.7)  # before any contact: +10 min
    a.sync()
    station = StationStore(clinic_url)
    try:
        on_station = station.queries.get_subject_by_code("P-12")
        station.update_subject(on_station.id, body_mass_kg=69.0)
        assert station.queries.get_subject(on_station.id).body_mass_kg == 69.0
    finally:
        station.close()
    a.sync()
    assert a.store.queries.get_subject(subject.id).body_mass_kg == 69.0
