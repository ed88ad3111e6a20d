"""Pendulum tests: the start request; identification requests (pendulum and tracking) and answers."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, Field

from control_core.wearer import WearerPreset
from server.schemas.common import Body, Finite, Id
from server.schemas.sessions import SafetyBody


class PendulumStart(Body):
    """``POST /api/pendulum-tests``: the protocol's parameters (unset: its defaults)."""

    subject_id: Id
    trials: int | None = Field(None, ge=1, le=10, description="Drops per test (clinicians repeat 3-5)")
    start_angle_rad: Finite | None = Field(None, ge=-math.pi, le=math.pi, description="Release angle, near extension")
    max_lift_speed_rad_s: Finite | None = Field(None, ge=0.1, le=5.0)
    min_move_time_s: Finite | None = Field(None, ge=0.2, le=10.0)
    hold_s: Finite | None = Field(None, ge=0.0, le=10.0)
    min_release_s: Finite | None = Field(None, ge=0.5, le=30.0)
    max_release_s: Finite | None = Field(None, ge=1.0, le=60.0)
    settle_time_s: Finite | None = Field(None, ge=0.1, le=5.0)
    rest_s: Finite | None = Field(None, ge=0.0, le=30.0)
    swing_min_rad: Finite | None = Field(None, ge=-math.pi, le=0.0, description="Lowest angle the swing may reach")
    swing_max_rad: Finite | None = Field(None, ge=-math.pi, le=math.pi)
    max_swing_speed_rad_s: Finite | None = Field(None, ge=1.0, le=30.0)
    safety: SafetyBody = Field(default_factory=lambda: SafetyBody())
    backend: str | None = Field(None, description="Actuator backend; the server's default when unset")
    wearer: WearerPreset = Field(WearerPreset.RELAXED, description="Simulated wearer (simulated legs only)")


PROTOCOL_FIELDS = (
    "trials",
    "start_angle_rad",
    "max_lift_speed_rad_s",
    "min_move_time_s",
    "hold_s",
    "min_release_s",
    "max_release_s",
    "settle_time_s",
    "rest_s",
    "swing_min_rad",
    "swing_max_rad",
    "max_swing_speed_rad_s",
)
"""The fields of :class:`PendulumStart` that are protocol parameters."""


class IdentifyBody(Body):
    """``POST /api/pendulum-tests/{id}/identifications``."""

    scale: Literal["hold", "anthropometric"] = Field(
        "hold", description="Where J comes from: the known torque of the hold before each release, or the subject's J"
    )
    reflex: bool | None = Field(
        None, description="Fit a stretch reflex too; null: the passive model, then with a reflex if it is refused"
    )
    trials: list[int] | None = Field(None, min_length=1, max_length=10, description="1-based trials (all when null)")


class TrackingIdentifyBody(Body):
    """``POST /api/sessions/{id}/identifications``: a tracking session identified alone."""

    actuator_delay_ticks: int | None = Field(
        None,
        ge=0,
        le=50,
        description="Loop ticks between writing a torque and its acting; null: estimated from the session (0-10)",
    )


class IdentificationOut(BaseModel):
    """An identification: its state and, once done, its result."""

    id: int
    session_id: int
    subject_id: int | None
    status: str
    reason: str
    options: dict[str, Any]
    result: dict[str, Any]
    created_at: str
    finished_at: str | None
    accepted_model_id: int | None


class SubjectModelOut(BaseModel):
    """One version of a subject's model."""

    id: int
    subject_id: int
    version: int
    plant_overrides: dict[str, Any]
    provenance: str
    source_session_id: int | None
    identification_id: int | None
    created_at: str
    plant: dict[str, float] | None = None
    current: bool = False
