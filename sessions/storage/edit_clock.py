"""The times that order edits of shared records: a hybrid logical clock per field.

Per field, the last edit wins (:mod:`sessions.storage.lww`), so an edit's time decides
merges and must not come from a device's wall clock alone: a device whose clock runs
10 minutes ahead would win every merge for 10 minutes, one behind would lose its edits.
An edit's time here has two parts:

- **Physical**: the device's clock corrected by its offset from the clinic database's
  clock, measured by the uploader at each contact (:func:`write_clock_offset`). A device
  that has met the clinic once stamps its edits in the clinic's time, whatever its own
  clock says; a device that never met it has no offset (0) and uses its own clock.
- **Logical**: at least a microsecond after the latest edit of the same field known
  here (made here or pulled), so an edit made after seeing another always comes after
  it, even when the clock jumped back since the last contact.

Edits made at the same time on two devices that have not seen each other's are
concurrent; the later corrected time wins, then the device id. The stamp is kept as the
edit's ``edited_at`` (the time shown in a patient's history); the device's own clock
reading is not stored. Edits made at the review station are stamped by the clinic
database's clock, after the latest edit of the field (:func:`clinic_stamps`).
"""

from __future__ import annotations

import json
import sqlite3
from datetime import datetime, timedelta
from typing import Any

from sessions.storage.values import from_db_time, to_db_time

CLOCK_OFFSET = "clinic_clock_offset_us"
"""The ``sync_state`` entry holding the clinic's clock minus this device's, in microseconds."""

TICK = timedelta(microseconds=1)
"""The logical step: an edit comes at least this long after the latest one it saw."""


def clock_offset(conn: sqlite3.Connection) -> timedelta:
    """The clinic's clock minus this device's, as last measured (zero before the first contact)."""
    row = conn.execute("SELECT value FROM sync_state WHERE name = ?", (CLOCK_OFFSET,)).fetchone()
    return timedelta(microseconds=int(row[0])) if row is not None else timedelta(0)


def write_clock_offset(conn: sqlite3.Connection, offset: timedelta) -> None:
    """Store a measured offset (inside the caller's transaction)."""
    micros = round(offset / TICK)
    conn.execute(
        "INSERT INTO sync_state (name, value) VALUES (?, ?) ON CONFLICT (name) DO UPDATE SET value = excluded.value",
        (CLOCK_OFFSET, str(micros)),
    )


def next_stamps(known: dict[str, list[str]], fields: list[str] | tuple[str, ...], now: datetime) -> dict[str, str]:
    """Each field's edit time: ``now`` (already corrected), or a tick after the latest edit known.

    Args:
        known: The record's ``field_times`` (``{field: [time, device]}``).
        fields: The fields edited.
        now: The corrected time of the edit.
    """
    out = {}
    for field in fields:
        stamp = now
        seen = known.get(field)
        if seen:
            latest = from_db_time(str(seen[0]))
            assert latest is not None
            stamp = max(stamp, latest + TICK)
        out[field] = to_db_time(stamp)
    return out


def local_stamps(
    conn: sqlite3.Connection, table: str, match: str, record_uuid: str, fields: list[str], wall: datetime
) -> dict[str, str]:
    """The edit times of fields edited on this device.

    Args:
        conn: The device's writer connection.
        table: The shared table; ``match`` its condition selecting the record of ``record_uuid``.
        record_uuid: The record.
        fields: The fields edited.
        wall: This device's clock's reading.
    """
    row = conn.execute(f"SELECT field_times FROM {table} WHERE {match}", (record_uuid,)).fetchone()
    known = json.loads(row[0] or "{}") if row is not None else {}
    return next_stamps(known, fields, wall + clock_offset(conn))


def clinic_stamps(conn: Any, table: str, record_uuid: str, fields: list[str]) -> dict[str, str]:
    """The edit times of fields edited in the clinic database itself (the station): its clock, after the latest."""
    row = conn.execute(
        f"SELECT clock_timestamp(), (SELECT field_times FROM {table} WHERE uuid = %s)", (record_uuid,)
    ).fetchone()
    return next_stamps(dict(row[1] or {}), fields, row[0])
