"""The device profile: which motor drives the joint, and how the joint is calibrated on it.

Kept per device in its database (edited from the page and the API), and given to the
CAN backends as driver options. Every session records the profile it ran with.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

from control_core.actuators.can.codec import CURRENT_FIRMWARE, MOTOR_TABLES, motor_ranges
from control_core.validation import ParameterError, require_range

TORQUE_SCALE_RANGE = (0.1, 10.0)
"""Joint torque per unit of the motor's torque field: a drive between 1:10 and 10:1."""


@dataclass(frozen=True, slots=True)
class DeviceProfile:
    """A device's motor and calibration.

    Attributes:
        motor_model: AK-series model (a key of ``MOTOR_TABLES``).
        firmware: The firmware's range table (``"current"``, ``"V2.0"``, ``"V1.1"``...).
        motor_id: The motor's CAN id.
        angle_offset_rad: Knee angle where the motor reads zero (the anatomical zero
            against the motor's); set by zeroing at a known pose.
        direction: +1 or -1: how the motor sits on the joint (a left and a right
            orthosis mirror each other).
        torque_scale: Joint torque per unit of the motor's torque field (the drive;
            record the value used).
        zeroed_at: When the motor was last zeroed (ISO 8601), None if never here.
    """

    motor_model: str = "AK80-9"
    firmware: str = CURRENT_FIRMWARE
    motor_id: int = 1
    angle_offset_rad: float = 0.0
    direction: int = 1
    torque_scale: float = 1.0
    zeroed_at: str | None = None

    def __post_init__(self) -> None:
        if self.motor_model not in MOTOR_TABLES:
            raise ParameterError("motor_model", f"unknown model {self.motor_model!r}; known: {', '.join(MOTOR_TABLES)}")
        if self.firmware not in MOTOR_TABLES[self.motor_model]:
            known = ", ".join(MOTOR_TABLES[self.motor_model])
            raise ParameterError("firmware", f"the {self.motor_model} has no table {self.firmware!r}; known: {known}")
        if isinstance(self.motor_id, bool) or not isinstance(self.motor_id, int) or not 1 <= self.motor_id <= 255:
            raise ParameterError("motor_id", f"must be an integer 1..255, got {self.motor_id!r}")
        require_range("angle_offset_rad", self.angle_offset_rad, -2 * math.pi, 2 * math.pi)
        if self.direction not in (1, -1) or isinstance(self.direction, bool):
            raise ParameterError("direction", f"must be +1 or -1, got {self.direction!r}")
        require_range("torque_scale", self.torque_scale, *TORQUE_SCALE_RANGE)

    @property
    def torque_capacity_nm(self) -> float:
        """The largest joint torque the motor can be commanded."""
        return self.torque_scale * motor_ranges(self.motor_model, self.firmware).torque_max_nm

    def driver_options(self) -> dict[str, Any]:
        """The CAN backends' options for this profile."""
        return {
            "model": self.motor_model,
            "firmware": self.firmware,
            "motor_id": self.motor_id,
            "angle_offset_rad": self.angle_offset_rad,
            "direction": self.direction,
            "torque_scale": self.torque_scale,
        }

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return asdict(self)

    def with_changes(self, **changes: Any) -> DeviceProfile:
        """A validated copy with some fields changed."""
        return replace(self, **changes)
