"""Dependencies shared by the routers: the objects the lifespan put on ``app.state``.

They are ``async`` on purpose: FastAPI runs plain-function dependencies in its thread
pool, a thread hop per dependency per request that cost more than the whole status
route.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from typing import Annotated, Any

from fastapi import Depends
from starlette.requests import HTTPConnection

from server.jobs.identification import IdentificationService
from server.jobs.pdfs import PdfJobs
from server.settings import Settings
from server.telemetry import TelemetryHub
from sessions.control.service import ControlService
from sessions.store_roles import (
    ROLE_NAMES,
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


def _role(name: str) -> Callable[[HTTPConnection], Awaitable[Any]]:
    """The dependency giving the store's role ``name`` (503 with the store's reason where it is not filled)."""
    if name not in ROLE_NAMES:
        raise ValueError(f"no store role {name!r}; the roles: {', '.join(ROLE_NAMES)}")

    async def role(conn: HTTPConnection) -> Any:
        roles: StoreRoles = conn.app.state.roles
        return roles.need(getattr(roles, name), name)

    role.__name__ = f"get_{name}"
    return role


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
PatientsDep = Annotated[PatientWriter, Depends(_role("patients"))]
PatientRemovalDep = Annotated[PatientRemover, Depends(_role("patient_removal"))]
NotesDep = Annotated[NotesWriter, Depends(_role("notes"))]
ProtocolsDep = Annotated[ProtocolWriter, Depends(_role("protocols"))]
DeviceProfileDep = Annotated[DeviceProfileWriter, Depends(_role("device_profile"))]
ServiceDep = Annotated[ControlService, Depends(get_service)]
HubDep = Annotated[TelemetryHub, Depends(get_hub)]
IdentificationDep = Annotated[IdentificationService, Depends(get_identification)]
PdfDep = Annotated[PdfJobs, Depends(get_pdfs)]
