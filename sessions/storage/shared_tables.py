"""The records every device shares through the clinic, merged field by field: their declarations.

Each is a :class:`~sessions.storage.lww.LwwTable` (the same names on the device and in the
clinic database): the device records its edits in its edits table and queues them
(:func:`sessions.storage.clinic_schema.record_edits`), the clinic merges them (last edit
of a field wins) and keeps every edit in its history table, and every device pulls the
merged records back (:mod:`sessions.clinic.cache`).

- :data:`SUBJECTS`: patients, by their uuid; the code is unique among live records.
- :data:`NOTES`: a session's note and ratings, by the *session's* uuid, so that a note
  written before its session reached the clinic needs no parent there (the station
  finds it by that uuid once the session arrives).
- :data:`PROTOCOLS`: saved exercises, by their own uuid; a patient's protocol names the
  patient by the patient's uuid (``subject_uuid``), a shared one has none. A deletion is
  an edit (``deleted`` true): the record stays in the clinic, hidden, and leaves every
  device.
"""

from __future__ import annotations

from sessions.storage.lww import LwwTable

STATION_DEVICE = "station"
"""The ``device_id`` of edits made at the clinic's review station."""

SUBJECT_FIELDS = ("code", "body_mass_kg", "height_m", "plant_overrides", "notes", "affected_side", "diagnosis")
"""The fields of a patient record that are edited and merged one by one."""

NOTE_FIELDS = ("note", "borg_cr10", "pain_nrs", "therapist_initials")
"""The fields of a session's notes that are edited and merged one by one."""

PROTOCOL_FIELDS = ("name", "subject_uuid", "description", "settings", "deleted")
"""The fields of a protocol that are edited and merged one by one."""

SUBJECTS = LwwTable(
    table="subjects",
    history="subject_history",
    local_edits="subject_edits",
    fields=SUBJECT_FIELDS,
    json_fields=("plant_overrides",),
    unique="code",
)
"""Patients: merged per field; the code is unique among live records."""

NOTES = LwwTable(
    table="session_notes",
    history="session_note_history",
    local_edits="session_note_edits",
    fields=NOTE_FIELDS,
    record_column="record_uuid",
    revision_sequence="session_note_revision",
    kind="note_edit",
    local_match="session_id = (SELECT id FROM sessions WHERE uuid = ?)",
)
"""A session's notes and ratings, by the session's uuid."""

WITHDRAWN_KIND = "session_withdrawn"
"""The outbox kind of a session deleted on its device before it was uploaded: its notes,
which may have gone up alone, are taken out of the clinic (by the session's uuid)."""

PROTOCOLS = LwwTable(
    table="protocols",
    history="protocol_history",
    local_edits="protocol_edits",
    fields=PROTOCOL_FIELDS,
    json_fields=("settings",),
    record_column="record_uuid",
    revision_sequence="protocol_revision",
    kind="protocol_edit",
)
"""Protocols, by their uuid; a deletion is the edit ``deleted = true``."""
