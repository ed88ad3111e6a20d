"""Bench procedures on a device without a session: the read-only check, and zeroing at a pose.

Both open the actuator, enable the motor and send zero-torque commands only (kp = kd =
0, no feed-forward torque: the motor is transparent), then disable it; neither ever
applies torque (zero on the wire is the torque field's code nearest 0, 4 mN m on an
AK80-9: the 12-bit field has no exact zero). They run on a device no session is using.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

from control_core.actuators.base import Actuator
from control_core.subject import TYPICAL_ADULT
from control_core.validation import ParameterError, require_range

CHECK_PERIOD_S = 0.01
"""Interval of the check's zero-torque commands (100 Hz)."""

BENCH_SUBJECT = replace(TYPICAL_ADULT, code="bench")
"""The leg an emulated motor carries during a bench procedure."""


@dataclass(frozen=True, slots=True)
class CheckReading:
    """One reading of the hardware check."""

    t_s: float
    angle_rad: float
    velocity_rad_s: float
    temperature_c: float
    error_code: int
    error: str
    fresh: bool

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (NaN temperatures stay NaN; JSON writers replace them)."""
        return asdict(self)


def hardware_check(
    actuator: Actuator,
    seconds: float,
    *,
    on_reading: Callable[[CheckReading], None] | None = None,
    should_stop: Callable[[], bool] = lambda: False,
) -> list[CheckReading]:
    """Enable the motor with zero torque, read it for ``seconds``, disable it.

    Args:
        actuator: A backend not started yet (it is stopped at the end, whatever happens).
        seconds: How long to read (0.1 to 60 s).
        on_reading: Called with each reading as it comes (a live display).
        should_stop: Polled between readings; True ends the check early.

    Returns:
        The readings, about 100 per second.

    Raises:
        ActuatorError: The actuator could not be started.
    """
    require_range("seconds", seconds, 0.1, 60.0)
    readings: list[CheckReading] = []
    try:
        first = actuator.start()
        began = time.monotonic()
        reading = first
        while True:
            now = time.monotonic() - began
            item = CheckReading(
                now,
                reading.angle_rad,
                reading.velocity_rad_s,
                reading.temperature_c,
                reading.error_code,
                actuator.fault_name(reading.error_code) if reading.error_code else "",
                reading.fresh,
            )
            readings.append(item)
            if on_reading is not None:
                on_reading(item)
            if now >= seconds or should_stop():
                break
            actuator.write(0.0)
            time.sleep(CHECK_PERIOD_S)
            reading = actuator.read()
    finally:
        actuator.stop()
    return readings


def zero_at_pose(actuator: Actuator, pose_rad: float) -> float:
    """Make the motor's zero the joint angle ``pose_rad`` (the leg held there); the angle read after.

    Raises:
        ParameterError: The backend cannot be zeroed.
        ActuatorError: The motor did not start or did not answer the zeroing.
    """
    set_zero = getattr(actuator, "set_zero", None)
    if set_zero is None:
        raise ParameterError("backend", f"the {actuator.name} backend has no motor to zero")
    try:
        actuator.start()
        reading = set_zero(pose_rad)
    finally:
        actuator.stop()
    return float(reading.angle_rad)
