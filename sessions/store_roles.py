"""What a store does, by role: the server and its routes ask for the role they need.

Three stores serve a server: the owner's :class:`~sessions.store.SessionStore` (every
role), :class:`~sessions.read_only.ReadOnlyStore` (the history only) and the clinic
station's :class:`~sessions.clinic.station.StationStore` (the history, patients' records
and session notes). Each role is a ``Protocol``; a store implements the ones it fills,
and nothing else: no method that only refuses. :class:`StoreRoles` says which roles the
server's store fills; one it does not is ``None`` beside the sentence saying why, and
:meth:`StoreRoles.need` raises that sentence (:class:`~sessions.errors.ReadOnlyStoreError`,
answered 503).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

from control_core.actuators.profile import DeviceProfile
from sessions.errors import READ_ONLY_REFUSAL, ReadOnlyStoreError
from sessions.models import Protocol as ProtocolRecord
from sessions.models import SessionNotes, Subject
from sessions.plant_models import IdentificationRecord, IdentificationStatus, SubjectModel

if TYPE_CHECKING:
    from sessions.clinic.reader import ClinicReader
    from sessions.reader import SessionReader
    from sessions.store import SessionStore

    HistoryReads = SessionReader | ClinicReader

_UNSET: Any = ...

T = TypeVar("T")


class HistoryStore(Protocol):
    """Every store: the history's queries and this device's profile."""

    @property
    def queries(self) -> HistoryReads:
        """The shared reader."""
        ...

    def reader(self) -> HistoryReads:
        """A reader of the caller's own (the caller closes it)."""
        ...

    def device_profile(self) -> DeviceProfile:
        """This device's profile as stored (the defaults where there is no device)."""
        ...

    def close(self) -> None:
        """Close the store's connections."""
        ...


class PatientWriter(Protocol):
    """Adds patients and changes their records."""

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
    ) -> Subject: ...

    def update_subject(
        self,
        subject_id: int,
        *,
        code: str = _UNSET,
        body_mass_kg: float | None = _UNSET,
        height_m: float | None = _UNSET,
        plant_overrides: dict[str, Any] | None = _UNSET,
        notes: str = _UNSET,
        affected_side: str = _UNSET,
        diagnosis: str = _UNSET,
    ) -> Subject: ...


class PatientRemover(Protocol):
    """Deletes patients (with their sessions when asked)."""

    def delete_subject(self, subject_id: int, *, cascade: bool = False) -> int: ...


class NotesWriter(Protocol):
    """Writes a session's notes and ratings."""

    def save_notes(
        self,
        session_id: int,
        *,
        note: str = "",
        borg_cr10: float | None = None,
        pain_nrs: int | None = None,
        therapist_initials: str = "",
    ) -> SessionNotes: ...


class ProtocolWriter(Protocol):
    """Saves, changes and deletes protocols (saved exercises)."""

    def create_protocol(
        self, name: str, settings: dict[str, Any], *, subject_id: int | None = None, description: str = ""
    ) -> ProtocolRecord: ...

    def update_protocol(
        self,
        protocol_id: int,
        *,
        name: str = _UNSET,
        settings: dict[str, Any] = _UNSET,
        subject_id: int | None = _UNSET,
        description: str = _UNSET,
    ) -> ProtocolRecord: ...

    def delete_protocol(self, protocol_id: int) -> None: ...


class IdentificationWriter(Protocol):
    """Records identifications of a session and makes one a patient's model."""

    def start_identification(self, session_id: int, options: dict[str, Any]) -> IdentificationRecord: ...

    def finish_identification(
        self,
        identification_id: int,
        status: IdentificationStatus,
        reason: str = "",
        result: dict[str, Any] | None = None,
    ) -> IdentificationRecord: ...

    def fail_unfinished_identifications(self, reason: str = ...) -> int: ...

    def accept_identification(
        self, identification_id: int, plant_overrides: dict[str, Any], provenance: str
    ) -> SubjectModel: ...


class DeviceProfileWriter(Protocol):
    """Keeps this device's profile (motor, calibration)."""

    def device_profile(self) -> DeviceProfile: ...

    def save_device_profile(self, profile: DeviceProfile) -> DeviceProfile: ...


ROLE_NAMES = ("patients", "patient_removal", "notes", "protocols", "identifications", "device_profile", "sessions")


@dataclass(frozen=True)
class StoreRoles:
    """The roles the server's store fills; each one it does not is ``None``, with why in ``refusals``.

    ``sessions`` is the recording store itself (sessions, their samples and events): one
    SQLite writer per database records them, so it is the owner's store or nothing.
    """

    history: HistoryStore
    patients: PatientWriter | None = None
    patient_removal: PatientRemover | None = None
    notes: NotesWriter | None = None
    protocols: ProtocolWriter | None = None
    identifications: IdentificationWriter | None = None
    device_profile: DeviceProfileWriter | None = None
    sessions: SessionStore | None = None
    refusals: Mapping[str, str] = field(default_factory=dict)
    """Role name -> why this store does not fill it (a role missing here: :data:`READ_ONLY_REFUSAL`)."""

    @classmethod
    def of_owner(cls, store: SessionStore) -> StoreRoles:
        """The owner of the database: every role."""
        return cls(store, store, store, store, store, store, store, store)

    @classmethod
    def history_only(cls, store: HistoryStore, why: str = READ_ONLY_REFUSAL) -> StoreRoles:
        """A store that shows the history and writes nothing."""
        return cls(store, refusals=dict.fromkeys(ROLE_NAMES, why))

    def why(self, role: str) -> str:
        """Why ``role`` is not filled here."""
        return self.refusals.get(role, READ_ONLY_REFUSAL)

    def need(self, role: T | None, name: str) -> T:
        """``role`` (the field called ``name``), or the refusal when this store does not fill it.

        Raises:
            ReadOnlyStoreError: The role is not filled (its reason, answered 503).
        """
        if role is None:
            raise ReadOnlyStoreError(self.why(name))
        return role
