"""Dependencies shared by the routers: the objects the lifespan put on ``app.state``.

They are ``async`` on purpose: FastAPI runs plain-function dependencies in its thread
pool, a thread hop per dependency per request that cost more than the whole status
route.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from starlette.requests import HTTPConnection

from server.jobs.identification import IdentificationService
from server.jobs.pdfs import PdfJobs
from server.service import ControlService
from server.settings import Settings
from server.telemetry import TelemetryHub
from sessions.store_roles import (
    DeviceProfileWriter,
    HistoryStore,
    NotesWriter,
    PatientRemover,
    PatientWriter,
    ProtocolWriter,
    StoreRoles,
)


async def get_settings(conn: HTTPConnection) -> Settings:
    """The app's settings."""
    return conn.app.state.settings  # type: ignore[no-any-return]


async def get_store(conn: HTTPConnection) -> HistoryStore:
    """The store's history (every store has it)."""
    return conn.app.state.store  # type: ignore[no-any-return]


def _roles(conn: HTTPConnection) -> StoreRoles:
    roles: StoreRoles = conn.app.state.roles
    return roles


async def get_patients(conn: HTTPConnection) -> PatientWriter:
    """Where patients are added and changed (503 with the reason where they are not)."""
    roles = _roles(conn)
    return roles.need(roles.patients, "patients")


async def get_patient_removal(conn: HTTPConnection) -> PatientRemover:
    """Where patients are deleted (503 with the reason where they are not)."""
    roles = _roles(conn)
    return roles.need(roles.patient_removal, "patient_removal")


async def get_notes(conn: HTTPConnection) -> NotesWriter:
    """Where sessions' notes and ratings are written (503 with the reason where they are not)."""
    roles = _roles(conn)
    return roles.need(roles.notes, "notes")


async def get_protocols(conn: HTTPConnection) -> ProtocolWriter:
    """Where protocols are written (503 with the reason where they are not)."""
    roles = _roles(conn)
    return roles.need(roles.protocols, "protocols")


async def get_device_profile(conn: HTTPConnection) -> DeviceProfileWriter:
    """Where this device's profile is kept (503 with the reason where it is not)."""
    roles = _roles(conn)
    return roles.need(roles.device_profile, "device_profile")


async def get_service(conn: HTTPConnection) -> ControlService:
    """The control service."""
    return conn.app.state.service  # type: ignore[no-any-return]


async def get_hub(conn: HTTPConnection) -> TelemetryHub:
    """The telemetry broadcaster."""
    return conn.app.state.hub  # type: ignore[no-any-return]


async def get_identification(conn: HTTPConnection) -> IdentificationService:
    """The background identification of pendulum tests."""
    return conn.app.state.identification  # type: ignore[no-any-return]


async def get_pdfs(conn: HTTPConnection) -> PdfJobs:
    """The app's PDF workers (``server.jobs.pdfs``)."""
    pdfs: PdfJobs = conn.app.state.pdfs
    return pdfs


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[HistoryStore, Depends(get_store)]
PatientsDep = Annotated[PatientWriter, Depends(get_patients)]
PatientRemovalDep = Annotated[PatientRemover, Depends(get_patient_removal)]
NotesDep = Annotated[NotesWriter, Depends(get_notes)]
ProtocolsDep = Annotated[ProtocolWriter, Depends(get_protocols)]
DeviceProfileDep = Annotated[DeviceProfileWriter, Depends(get_device_profile)]
ServiceDep = Annotated[ControlService, Depends(get_service)]
HubDep = Annotated[TelemetryHub, Depends(get_hub)]
IdentificationDep = Annotated[IdentificationService, Depends(get_identification)]
PdfDep = Annotated[PdfJobs, Depends(get_pdfs)]
