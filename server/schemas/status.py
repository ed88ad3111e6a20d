"""Health, status and the live telemetry message."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from control_core.contract import PERIOD_S

ServiceState = Literal["idle", "running", "stopping", "faulted", "estopped"]


class EstopListenerOut(BaseModel):
    """How the e-stop listener is (see ``server.estop.process.ListenerHealth``)."""

    state: Literal["up", "restarting", "down"]
    restarts: int = Field(description="Times it was found dead or hung and restarted")
    last_problem: str | None = None
    last_problem_at: float | None = Field(None, description="When, in wall time (s)")


class HealthOut(BaseModel):
    """``GET /api/health``."""

    ok: bool
    version: str
    estop_port: int | None = Field(None, description="Port of the e-stop listener (POST /api/estop there too)")
    estop_listener: EstopListenerOut | None = None
    token_required: bool = False
    read_only: bool = False
    view_port: int | None = Field(None, description="Port the page embeds the 3D view from (its own origin)")


class TimingOut(BaseModel):
    """The control loop's timing statistics over the session so far (lateness of tick starts, in us)."""

    ticks: int = 0
    missed_ticks: int = 0
    late_ticks: int = 0
    worst_missed_streak: int = 0
    achieved_rate_hz: float = 0.0
    lateness_p50_us: float = 0.0
    lateness_p99_us: float = 0.0
    lateness_max_us: float = 0.0
    period_s: float = PERIOD_S
    realtime_priority: bool = False


class ViewerOut(BaseModel):
    """Where the viser server runs (its port may differ from the configured one)."""

    enabled: bool
    requested_port: int | None = None
    port: int | None = None
    port_moved: bool = False
    warning: str | None = None
    clients: int = Field(0, description="viser clients connected (the page's embedded view is one)")


class StatusOut(BaseModel):
    """``GET /api/status``: the live state. Angles in rad, torque in N m.

    Values are null when no session has run (or the loop reported a non-finite one).
    """

    state: ServiceState
    session_id: int | None
    t_s: float | None = None
    q_des_rad: float | None = None
    q_rad: float | None = None
    qd_rad_s: float | None = None
    error_rad: float | None = None
    tau_nm: float | None = None
    kp: float | None = None
    ki: float | None = None
    kd: float | None = None
    flags: int = 0
    gain_limits_active: list[str] = Field(default_factory=list)
    reason: str = ""
    rmse_rad: float | None = None
    dropped_samples: int = 0
    exercise_end_t_s: float | None = Field(
        None, description="Session time the exercise ended at (a stop, its completion or a safety stop); null before"
    )
    at_assistance_limit: bool = Field(False, description="The latest tick's torque was capped at the assistance limit")
    ending: Literal["completed", "stopped", "estopped", "faulted"] | None = Field(
        None, description="How the last session ended, once it has (null while one runs or before any)"
    )
    timing: TimingOut = Field(default_factory=TimingOut)
    backend: str
    recorder_ok: bool = True
    read_only: bool = False
    viewer: ViewerOut
