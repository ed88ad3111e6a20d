"""Session start, limit changes and the session records."""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, Field, field_validator

from control_core.actuators.registry import backend_names
from control_core.controllers import ControllerKind, ControllerPreset
from control_core.safety import SafetyLimits
from control_core.trajectories import TrajectoryKind
from control_core.validation import domains
from control_core.wearer import WearerPreset
from server.schemas.common import Body, Finite, Id, within


class AdaptationBody(Body):
    """Adaptation rate lambda per gain (APID/APSMC); unset fields keep the preset's."""

    kp: Finite | None = Field(None, ge=0, le=1e7)
    ki: Finite | None = Field(None, ge=0, le=1e7)
    kd: Finite | None = Field(None, ge=0, le=1e7)


class GainLimitsBody(Body):
    """Gain limits ([min, max] and largest rate per gain); unset fields keep the current ones."""

    kp_min: Finite | None = Field(None, ge=0, le=1e5)
    kp_max: Finite | None = Field(None, ge=0, le=1e5)
    ki_min: Finite | None = Field(None, ge=0, le=1e5)
    ki_max: Finite | None = Field(None, ge=0, le=1e5)
    kd_min: Finite | None = Field(None, ge=0, le=1e4)
    kd_max: Finite | None = Field(None, ge=0, le=1e4)
    kp_rate_max_per_s: Finite | None = Field(None, ge=1e-6, le=1e7)
    ki_rate_max_per_s: Finite | None = Field(None, ge=1e-6, le=1e7)
    kd_rate_max_per_s: Finite | None = Field(None, ge=1e-6, le=1e7)


class ControllerBody(Body):
    """The control law; unset gains and options come from ``preset``."""

    kind: ControllerKind = ControllerKind.APSMC
    preset: ControllerPreset = ControllerPreset.DEFAULT
    kp: Finite | None = Field(None, ge=0, le=1e5)
    ki: Finite | None = Field(None, ge=0, le=1e5)
    kd: Finite | None = Field(None, ge=0, le=1e4)
    h_s: Finite | None = Field(None, ge=1e-4, le=10)
    force_limit_nm: Finite | None = Field(None, ge=0.01, le=100)
    adaptation: AdaptationBody = Field(default_factory=lambda: AdaptationBody())
    gain_limits: GainLimitsBody = Field(default_factory=lambda: GainLimitsBody())


class TrajectoryBody(Body):
    """A desired-angle trajectory: ``kind`` and that kind's parameters (rad, s).

    ``sine``: centre_rad, amplitude_rad, period_s, duration_s. ``safety_step``: the
    sine's, plus switch_time_s and final_rad. ``hold``: angle_rad, duration_s.
    ``min_jerk``: start_rad, end_rad, move_time_s, start_time_s, duration_s. Unset
    parameters take the kind's defaults; a parameter of another kind answers 422.
    """

    kind: TrajectoryKind = TrajectoryKind.SINE
    centre_rad: Finite | None = Field(None, ge=-math.pi, le=math.pi)
    amplitude_rad: Finite | None = Field(None, ge=0, le=math.pi)
    period_s: Finite | None = Field(None, ge=0.05, le=120)
    switch_time_s: Finite | None = Field(None, ge=0, le=3600)
    final_rad: Finite | None = Field(None, ge=-math.pi, le=math.pi)
    angle_rad: Finite | None = Field(None, ge=-math.pi, le=math.pi)
    start_rad: Finite | None = Field(None, ge=-math.pi, le=math.pi)
    end_rad: Finite | None = Field(None, ge=-math.pi, le=math.pi)
    move_time_s: Finite | None = Field(None, ge=0.05, le=600)
    start_time_s: Finite | None = Field(None, ge=0, le=3600)
    duration_s: Finite | None = Field(None, ge=0.001, le=3600)


_SAFETY = domains(SafetyLimits)


class SafetyBody(Body):
    """Supervisor limits; unset fields keep the defaults (range of motion: the subject's).

    A range of motion given here may only narrow the subject's. Each field's bounds are
    the domain :class:`~control_core.safety.SafetyLimits` declares for it.
    """

    rom_min_rad: Finite | None = within(_SAFETY["rom_min_rad"])
    rom_max_rad: Finite | None = within(_SAFETY["rom_max_rad"])
    rom_margin_rad: Finite | None = within(_SAFETY["rom_margin_rad"])
    velocity_limit_rad_s: Finite | None = within(_SAFETY["velocity_limit_rad_s"])
    tracking_error_limit_rad: Finite | None = within(_SAFETY["tracking_error_limit_rad"])
    feedback_timeout_s: Finite | None = within(_SAFETY["feedback_timeout_s"])
    max_stall_s: Finite | None = within(_SAFETY["max_stall_s"])
    damping_nm_s_rad: Finite | None = within(_SAFETY["damping_nm_s_rad"])
    damping_torque_max_nm: Finite | None = within(_SAFETY["damping_torque_max_nm"])
    ramp_s: Finite | None = within(_SAFETY["ramp_s"])
    damping_s: Finite | None = within(_SAFETY["damping_s"])
    estop_damping_s: Finite | None = within(_SAFETY["estop_damping_s"])
    estop_ramp_s: Finite | None = within(_SAFETY["estop_ramp_s"])


class SessionSettings(Body):
    """What a session runs: everything of a start but the patient (a protocol's settings)."""

    controller: ControllerBody = Field(default_factory=lambda: ControllerBody())
    trajectory: TrajectoryBody = Field(default_factory=lambda: TrajectoryBody())
    safety: SafetyBody = Field(default_factory=lambda: SafetyBody())
    backend: str | None = Field(None, description="Actuator backend; the server's default when unset")
    wearer: WearerPreset = WearerPreset.RELAXED
    fade_in_s: Finite = Field(1.0, ge=0, le=10, description="Trajectory blend from the leg's angle (s)")
    authority_fade_s: Finite = Field(
        0.25, ge=0.01, le=5, description="Blend of the law's torque from 0 to full at the start (s)"
    )

    @field_validator("backend")
    @classmethod
    def _known_backend(cls, value: str | None) -> str | None:
        """A backend this software has (checked when a protocol is saved, not only when it runs)."""
        if value is not None and value not in backend_names():
            raise ValueError(f"must be one of {', '.join(backend_names())}")
        return value


class SessionStart(SessionSettings):
    """``POST /api/sessions``: everything but ``subject_id`` has defaults."""

    subject_id: Id


class LimitsPatch(Body):
    """``PATCH /api/sessions/{id}/limits``: partial gain and/or safety limits."""

    gain_limits: GainLimitsBody | None = None
    safety: SafetyBody | None = None


class StopAnswer(BaseModel):
    """Answer of stop and e-stop requests."""

    id: int | None
    state: str
    accepted_wall_time: float | None = Field(
        None, description="When the server passed the request on to the loop (Unix time, s)."
    )


class GainLimitTimes(BaseModel):
    """Time each gain spent held by a limit."""

    kp: float
    ki: float
    kd: float


class SummaryOut(BaseModel):
    """Summary metrics of a session."""

    n_samples: int
    rmse_rad: float | None
    max_abs_error_rad: float | None
    max_abs_torque_nm: float | None
    gain_limit_time_s: GainLimitTimes
    timing: dict[str, Any]


class SessionOut(BaseModel):
    """A session record."""

    id: int
    subject_id: int | None
    subject_code: str | None
    status: str
    reason: str
    controller: str | None
    trajectory_kind: str | None
    backend: str | None
    started_at: str | None
    ended_at: str | None
    duration_s: float | None
    config: dict[str, Any]
    summary: SummaryOut
    ending: dict[str, str] = Field(description="How it ended, in words: kind (the status), title, detail")
    uuid: str | None = Field(None, description="Global id: the same on the device and in the clinic database")
    device_id: str | None = Field(None, description="The device that recorded it")


class SessionList(BaseModel):
    """A page of sessions, newest first."""

    items: list[SessionOut]
    total: int
