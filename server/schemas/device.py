"""The device profile, zeroing and the hardware check."""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, Field

from control_core.actuators.profile import TORQUE_SCALE_RANGE
from server.schemas.common import Body, Finite


class DeviceProfileBody(Body):
    """``PUT /api/device``: the fields to change (the others stay)."""

    motor_model: str | None = Field(None, max_length=32)
    firmware: str | None = Field(None, max_length=32)
    motor_id: int | None = Field(None, ge=1, le=255)
    angle_offset_rad: Finite | None = Field(None, ge=-2 * math.pi, le=2 * math.pi)
    direction: int | None = Field(None, description="+1 or -1")
    torque_scale: Finite | None = Field(None, ge=TORQUE_SCALE_RANGE[0], le=TORQUE_SCALE_RANGE[1])


class ZeroBody(Body):
    """``POST /api/device/zero``: the joint angle the leg is held at while the motor zeroes."""

    pose_rad: Finite = Field(ge=-math.pi, le=math.pi)


class CheckBody(Body):
    """``POST /api/device/check``: how long to read the motor."""

    seconds: Finite = Field(3.0, ge=0.1, le=60.0)


class DeviceOut(BaseModel):
    """The device: its profile, the motor's capacity at the joint, what can be chosen."""

    profile: dict[str, Any]
    torque_capacity_nm: float
    backend: str
    models: dict[str, list[str]]
