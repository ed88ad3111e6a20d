"""The clinic database: replication status, devices, patient conflicts, a patient's progress."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from server.schemas.common import Body
from server.schemas.subjects import CODE_PATTERN

UUID_PATTERN = r"^[0-9a-fA-F]{8}-[0-9a-fA-F]{4}-[0-9a-fA-F]{4}-[0-9a-fA-F]{4}-[0-9a-fA-F]{12}$"


class OutboxProblem(BaseModel):
    """An item the clinic refused so far."""

    kind: str
    ref: str
    attempts: int
    error: str


class ClinicStatusOut(BaseModel):
    """``GET /api/clinic``: whether a clinic database is configured, and what is still to send."""

    configured: bool
    mode: Literal["local", "device", "station"] = Field(
        description="local: no clinic database; device: uploads to it; station: serves it"
    )
    target: str | None = Field(None, description="user@host:port/dbname of the clinic database (never a password)")
    device_id: str | None = None
    state: str = Field(
        "idle", description="starting, idle, uploading, offline (cannot reach it) or error (it refused an item)"
    )
    pending: dict[str, int] = Field(default_factory=dict, description="Items still to send, by kind")
    pending_total: int = 0
    uploaded: dict[str, int] = Field(default_factory=dict, description="Items sent since this server started")
    last_success_at: float | None = Field(None, description="Unix time of the last complete round")
    last_error: str | None = None
    last_error_at: float | None = None
    deferred_subjects: int = Field(0, description="Patients from the clinic whose code is taken here: a conflict")
    deferred: dict[str, int] = Field(
        default_factory=dict,
        description="Records from the clinic left aside, by table (a protocol whose patient is not here yet)",
    )
    problems: list[OutboxProblem] = Field(default_factory=list)
    devices: int | None = Field(None, description="Station: devices that sent something")


class DeviceOut(BaseModel):
    """A device known to the clinic database."""

    device_id: str
    first_seen: str
    last_seen: str
    software_version: str | None
    sessions: int


class ConflictSide(BaseModel):
    """The other patient of a conflict."""

    uuid: str
    code: str
    origin_device: str | None
    created_at: str


class ConflictOut(BaseModel):
    """A patient whose code another patient has (both created offline on different devices)."""

    uuid: str
    code: str
    origin_device: str | None
    created_at: str
    other: ConflictSide


class ResolveBody(Body):
    """How to resolve a conflict: ``merge`` this patient into the other (its sessions move there),
    or ``rename`` it to ``code``."""

    action: Literal["merge", "rename"]
    code: str | None = Field(None, pattern=CODE_PATTERN, description="The new code (rename only)")


class ResolveOut(BaseModel):
    """What was done."""

    uuid: str
    action: str
    merged_into: str | None = None
    code: str | None = None
