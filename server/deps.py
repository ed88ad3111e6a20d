"""Dependencies shared by the routers: the objects the lifespan put on ``app.state``.

They are ``async`` on purpose: FastAPI runs plain-function dependencies in its thread
pool, a thread hop per dependency per request that cost more than the whole status
route.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from starlette.requests import HTTPConnection

from server.identification import IdentificationService
from server.pdf_jobs import PdfJobs
from server.service import ControlService
from server.settings import Settings
from server.telemetry import TelemetryHub
from sessions.store import Store


async def get_settings(conn: HTTPConnection) -> Settings:
    """The app's settings."""
    return conn.app.state.settings  # type: ignore[no-any-return]


async def get_store(conn: HTTPConnection) -> Store:
    """The session store."""
    return conn.app.state.store  # type: ignore[no-any-return]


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
    """The app's PDF workers (``server.pdf_jobs``)."""
    pdfs: PdfJobs = conn.app.state.pdfs
    return pdfs


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[Store, Depends(get_store)]
ServiceDep = Annotated[ControlService, Depends(get_service)]
HubDep = Annotated[TelemetryHub, Depends(get_hub)]
IdentificationDep = Annotated[IdentificationService, Depends(get_identification)]
PdfDep = Annotated[PdfJobs, Depends(get_pdfs)]
