"""The review station's store: the clinic database, read-only but for notes, ratings, patients and protocols.

``orthosis serve --store postgresql://...`` serves the history of every device from the
clinic database, with no control loop. Its queries run on read-only connections
(``default_transaction_read_only``); the only writes it makes are patient records,
protocols and sessions' notes and ratings (created or edited here as edits of the
station, merged like any device's, and pulled back by the devices) and the resolution of
patient conflicts, on a connection of their own. It fills no other role
(:meth:`StationStore.roles`): sessions, samples, identifications and the device profile
are written on the devices (503 here, with the reason).
"""

from __future__ import annotations

import queue
import uuid
from typing import Any

import psycopg

from control_core.actuators.profile import DeviceProfile
from sessions.clinic.connection import ClinicUnavailableError, connect, failure_text
from sessions.clinic.reader import ClinicReader
from sessions.clinic.replication import NOTES, PROTOCOLS, SUBJECTS
from sessions.clinic.schema import migrate_pg
from sessions.errors import NotFoundError
from sessions.models import Protocol, SessionNotes, Subject
from sessions.storage.checks import check_subject, check_subject_field
from sessions.storage.clinical_writes import UNSET, check_notes, protocol_changes
from sessions.storage.edit_clock import clinic_stamps
from sessions.storage.lww import Edit, LwwTable, list_conflicts, push_edits, resolve_conflict
from sessions.storage.shared_tables import STATION_DEVICE
from sessions.store_roles import StoreRoles

STATION_REFUSAL = (
    "this is the clinic's review station: it runs no control loop; sessions are recorded on a device's server"
)
"""Why the station starts no session."""

_POOL_SIZE = 4


def clinic_conflicts(conninfo: str) -> list[dict[str, Any]]:
    """Patients created with the same code on two devices, waiting for a person.

    Raises:
        ClinicUnavailableError: The clinic database cannot be reached (scrubbed message).
    """
    try:
        with connect(conninfo, read_only=True, autocommit=True) as conn:
            return list_conflicts(conn, SUBJECTS)
    except psycopg.Error as exc:
        raise ClinicUnavailableError(f"clinic database: {failure_text(exc, conninfo)}") from None


def resolve_clinic_conflict(conninfo: str, subject_uuid: str, action: str, code: str | None) -> dict[str, Any]:
    """Resolve a conflict in the clinic database (``merge`` into the other patient, or ``rename`` to ``code``).

    A merge moves the patient's protocols to the other patient too.

    Raises:
        NotFoundError: No such patient in conflict.
        DuplicateSubjectError: ``code`` is taken too.
        ClinicUnavailableError: The clinic database cannot be reached (scrubbed message).
    """
    try:
        with connect(conninfo) as conn, conn.transaction():
            done = resolve_conflict(conn, SUBJECTS, subject_uuid, action, new_value=code, by=STATION_DEVICE)
            if action == "merge":
                _move_protocols(conn, subject_uuid, str(done["merged_into"]))
            return done
    except psycopg.Error as exc:
        raise ClinicUnavailableError(f"clinic database: {failure_text(exc, conninfo)}") from None


def _move_protocols(conn: Any, from_uuid: str, to_uuid: str) -> None:
    """The protocols of a patient merged into another follow it: edits of the station, pulled by every device."""
    rows = conn.execute(
        "SELECT uuid::text FROM protocols WHERE subject_uuid = %s AND NOT deleted", (from_uuid,)
    ).fetchall()
    edits = []
    for (protocol_uuid,) in rows:
        stamp = clinic_stamps(conn, PROTOCOLS.table, protocol_uuid, ["subject_uuid"])["subject_uuid"]
        edits.append(Edit(str(uuid.uuid4()), protocol_uuid, "subject_uuid", to_uuid, stamp, STATION_DEVICE))
    push_edits(conn, PROTOCOLS, edits)


class _PooledReader(ClinicReader):
    """A reader that goes back to its station's pool when closed."""

    pool: queue.LifoQueue[ClinicReader]

    def close(self) -> None:
        try:
            self.pool.put_nowait(self)
        except queue.Full:
            super().close()

    def dispose(self) -> None:
        super().close()


class StationStore:
    """The clinic database as the server's store.

    Args:
        conninfo: libpq connection string or URL.

    Raises:
        ClinicUnavailableError: The database cannot be reached.
        SchemaError: Its schema is newer than this software.
    """

    def __init__(self, conninfo: str) -> None:
        self.conninfo = conninfo
        with connect(conninfo) as conn:
            migrate_pg(conn)
        self._pool: queue.LifoQueue[ClinicReader] = queue.LifoQueue(_POOL_SIZE)
        self._queries = ClinicReader(conninfo)

    @property
    def queries(self) -> ClinicReader:
        """The shared reader."""
        return self._queries

    def reader(self) -> ClinicReader:
        """A reader of one's own (closing it returns it to a small pool)."""
        try:
            return self._pool.get_nowait()
        except queue.Empty:
            reader = _PooledReader(self.conninfo)
            reader.pool = self._pool
            return reader

    # -- patients: the station's writes ------------------------------------------------

    def _edit(self, record_uuid: str, values: dict[str, Any], *, spec: LwwTable = SUBJECTS) -> None:
        """Edits of the station, merged in one transaction (a taken patient code: 409)."""
        try:
            with connect(self.conninfo) as conn, conn.transaction():
                stamps = clinic_stamps(conn, spec.table, record_uuid, list(values))
                edits = [
                    Edit(str(uuid.uuid4()), record_uuid, f, v, stamps[f], STATION_DEVICE) for f, v in values.items()
                ]
                push_edits(conn, spec, edits, strict_unique=True)
        except psycopg.Error as exc:
            raise ClinicUnavailableError(f"clinic database: {failure_text(exc, self.conninfo)}") from None

    def create_subject(
        self,
        code: str,
        *,
        body_mass_kg: float | None = None,
        height_m: float | None = None,
        plant_overrides: dict[str, Any] | None = None,
        notes: str = "",
        affected_side: str = "",
        diagnosis: str = "",
    ) -> Subject:
        """Add a patient (its code must be free: 409 otherwise)."""
        values = check_subject(code, body_mass_kg, height_m, plant_overrides, notes, affected_side, diagnosis)
        subject_uuid = str(uuid.uuid4())
        self._edit(subject_uuid, values)
        return self._by_uuid(subject_uuid)

    def update_subject(self, subject_id: int, **changes: Any) -> Subject:
        """Change some fields of a patient (as an edit of the station, merged like any other)."""
        current = self._queries.get_subject(subject_id)
        values = {name: check_subject_field(name, value) for name, value in changes.items()}
        assert current.uuid is not None
        if values:
            self._edit(current.uuid, values)
        return self._queries.get_subject(subject_id)

    def _by_uuid(self, subject_uuid: str) -> Subject:
        row = self._queries._one("SELECT id FROM subjects WHERE uuid::text = ?", (subject_uuid,))
        assert row is not None
        return self._queries.get_subject(int(row[0]))

    # -- protocols: the station's writes ------------------------------------------------

    def _subject_uuid(self, subject_id: int | None) -> str | None:
        if subject_id is None:
            return None
        subject_uuid = self._queries.get_subject(subject_id).uuid  # NotFoundError when there is none
        assert subject_uuid is not None
        return subject_uuid

    def create_protocol(
        self, name: str, settings: dict[str, Any], *, subject_id: int | None = None, description: str = ""
    ) -> Protocol:
        """Save a protocol, as edits of the station (every device pulls it).

        Raises:
            NotFoundError: ``subject_id`` does not exist.
            InvalidValueError: An empty name or settings that are not a mapping.
        """
        values = protocol_changes(name, settings, description)
        values |= {"subject_uuid": self._subject_uuid(subject_id), "deleted": False}
        protocol_uuid = str(uuid.uuid4())
        self._edit(protocol_uuid, values, spec=PROTOCOLS)
        return self._protocol_by_uuid(protocol_uuid)

    def update_protocol(
        self,
        protocol_id: int,
        *,
        name: str = UNSET,
        settings: dict[str, Any] = UNSET,
        subject_id: int | None = UNSET,
        description: str = UNSET,
    ) -> Protocol:
        """Change some fields of a protocol (edits of the station, merged like a device's).

        Raises:
            NotFoundError: No such protocol, or no such ``subject_id``.
            InvalidValueError: An empty name or settings that are not a mapping.
        """
        current = self._queries.get_protocol(protocol_id)
        edits = protocol_changes(name, settings, description)
        if subject_id is not UNSET:
            edits["subject_uuid"] = self._subject_uuid(subject_id)
        assert current.uuid is not None
        if edits:
            self._edit(current.uuid, edits, spec=PROTOCOLS)
        return self._queries.get_protocol(protocol_id)

    def delete_protocol(self, protocol_id: int) -> None:
        """Delete a protocol: it leaves every device at its next pull; the clinic keeps it, marked deleted.

        Raises:
            NotFoundError: No such protocol.
        """
        current = self._queries.get_protocol(protocol_id)
        assert current.uuid is not None
        self._edit(current.uuid, {"deleted": True}, spec=PROTOCOLS)

    def _protocol_by_uuid(self, protocol_uuid: str) -> Protocol:
        row = self._queries._one("SELECT id FROM protocols WHERE uuid::text = ?", (protocol_uuid,))
        assert row is not None
        return self._queries.get_protocol(int(row[0]))

    # -- session notes and ratings: the station's writes ---------------------------------

    def save_notes(
        self,
        session_id: int,
        *,
        note: str = "",
        borg_cr10: float | None = None,
        pain_nrs: int | None = None,
        therapist_initials: str = "",
    ) -> SessionNotes:
        """Write a session's notes and ratings: the fields that changed, as edits of the station.

        Raises:
            NotFoundError: No such session.
            InvalidValueError: A rating outside 0-10 (pain: a whole number), bad initials.
        """
        values = check_notes(note, borg_cr10, pain_nrs, therapist_initials)
        row = self._queries._one("SELECT uuid::text FROM sessions WHERE id = ?", (session_id,))
        if row is None:
            raise NotFoundError("session", session_id)
        current = self._queries.get_notes(session_id).to_dict()
        changed = {k: v for k, v in values.items() if v != current[k]}
        if changed:
            self._edit(str(row[0]), changed, spec=NOTES)
        return self._queries.get_notes(session_id)

    def device_profile(self) -> DeviceProfile:
        """The station has no device: the defaults."""
        return DeviceProfile()

    def roles(self) -> StoreRoles:
        """The history, patients (not their deletion), notes and protocols; the rest is written on the devices."""
        on_devices = {
            "patient_removal": "patients are not deleted here (their sessions stay in the clinic's record)",
            "device_profile": "a device profile is changed on its device",
            "identifications": "a session is identified on the device that recorded it",
        }
        refusals = {role: f"the clinic station shows every device's history; {why}" for role, why in on_devices.items()}
        refusals["sessions"] = STATION_REFUSAL
        return StoreRoles(self, patients=self, notes=self, protocols=self, refusals=refusals)

    def close(self) -> None:
        """Close the readers."""
        self._queries.close()
        while True:
            try:
                reader = self._pool.get_nowait()
            except queue.Empty:
                return
            if isinstance(reader, _PooledReader):
                reader.dispose()
