"""The clinic database: what is still to send, the devices, patients' conflicts."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Request

from server.deps import SettingsDep, StoreDep
from server.errors import WRITE, ConflictError, answers, field_error
from server.schemas.clinic import UUID_PATTERN, ClinicStatusOut, ConflictOut, DeviceOut, ResolveBody, ResolveOut
from server.settings import Settings
from sessions.clinic.connection import describe
from sessions.errors import READ_ONLY_REFUSAL, NotFoundError

router = APIRouter(prefix="/api/clinic", tags=["clinic"])

SubjectUuid = Annotated[str, Path(pattern=UUID_PATTERN)]


def _conninfo(settings: Settings) -> str:
    url = settings.store_url or settings.clinic_url
    if url is None:
        raise NotFoundError("clinic database", "(none configured: --clinic or --store postgresql://...)")
    return url


@router.get("", response_model=ClinicStatusOut, responses=answers(503))
def clinic_status(request: Request, store: StoreDep, settings: SettingsDep) -> dict[str, Any]:
    """Whether a clinic database is configured and, on a device, what is still to send and why not."""
    uploader = getattr(request.app.state, "uploader", None)
    if uploader is not None:
        with store.reader() as reader:
            return uploader.describe(reader)  # type: ignore[no-any-return]
    if settings.station:
        devices = store.queries.list_devices()  # type: ignore[union-attr]
        target = describe(settings.store_url or "")
        return {"configured": True, "mode": "station", "target": target, "state": "online", "devices": len(devices)}
    return {"configured": False, "mode": "local", "state": "idle"}


@router.get("/devices", response_model=list[DeviceOut], responses=answers(404, 503))
def list_devices(store: StoreDep, settings: SettingsDep) -> list[dict[str, Any]]:
    """The devices whose sessions the station shows (station only; 404 elsewhere)."""
    if not settings.station:
        raise NotFoundError("device list", "(only the clinic station has one)")
    return store.queries.list_devices()  # type: ignore[union-attr]


@router.get("/conflicts", response_model=list[ConflictOut], responses=answers(404, 503))
def list_conflicts(settings: SettingsDep) -> list[dict[str, Any]]:
    """Patients created with the same code on two devices while offline, waiting for a person."""
    from sessions.clinic.station import clinic_conflicts

    return clinic_conflicts(_conninfo(settings))


@router.post("/conflicts/{subject_uuid}/resolve", response_model=ResolveOut, responses=answers(*WRITE, 404, 409, 503))
def resolve_conflict(subject_uuid: SubjectUuid, body: ResolveBody, settings: SettingsDep) -> dict[str, Any]:
    """Resolve a conflict: merge the patient into the other one, or rename it (409 when the code is taken)."""
    from sessions.clinic.station import resolve_clinic_conflict

    if settings.read_only:
        raise ConflictError(READ_ONLY_REFUSAL)
    if body.action == "rename" and body.code is None:
        raise field_error(("body", "code"), "a rename needs the new code")
    if body.action == "merge" and body.code is not None:
        raise field_error(("body", "code"), "a merge keeps the other patient's code: give no code", body.code)
    return resolve_clinic_conflict(_conninfo(settings), subject_uuid, body.action, body.code)
