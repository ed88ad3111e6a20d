"""The safety supervisor: per-tick checks and the one safe stop they all lead to.

Checks, every tick (:meth:`SafetySupervisor.check`): range of motion with a margin,
joint velocity, tracking error, feedback missing or stale for longer than
``feedback_timeout_s``, non-finite numbers (angle, velocity, target, controller
torque, gains), a motor error code, a streak of missed deadlines, e-stop.

Any trip starts the same safe stop (:meth:`SafetySupervisor.safe_stop_torque`):

1. ramp, over ``ramp_s``, from the last commanded torque to a damping-only command
   ``tau = -D q'`` bounded by ``damping_torque_max_nm`` (zero when the velocity is
   not trustworthy);
2. hold the damping command for ``damping_s``;
3. ramp it to zero over ``ramp_s``;
4. then the loop tells the motor to leave its active mode.

An e-stop uses the short profile (``estop_ramp_s``, ``estop_damping_s``: 20 ms by
default) so the session has ended within a few tens of milliseconds of the request.
Torque written is also clamped by the actuator to its limit, whatever was computed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from control_core.validation import ParameterError, require_non_negative, require_positive


def exceeding(value: float, limit: float, digits: int) -> str:
    """``value`` with ``digits`` decimals, or more (up to 6) until its magnitude reads above ``limit``.

    A tripped limit is never reported as equal to it: 0.80004 against 0.8 reads
    "0.80004", not "0.800".
    """
    for decimals in range(digits, 7):
        text = f"{value:.{decimals}f}"
        if abs(float(text)) > limit:
            return text
    return repr(value)


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """Limits the supervisor enforces.

    Attributes:
        rom_min_rad, rom_max_rad: Range of motion.
        rom_margin_rad: Tolerance beyond the range before tripping.
        velocity_limit_rad_s: Largest measured joint speed.
        tracking_error_limit_rad: Largest |q_des - q|.
        feedback_timeout_s: Longest time without fresh feedback.
        max_missed_streak: Deadlines missed in a row that trip the supervisor.
        damping_nm_s_rad: D of the damping-only command.
        damping_torque_max_nm: Bound of the damping command.
        ramp_s: Duration of each ramp of the safe stop.
        damping_s: Damping hold of the safe stop.
        estop_damping_s: Damping hold after an e-stop (shorter).
        estop_ramp_s: Duration of each ramp after an e-stop.
    """

    rom_min_rad: float = -1.75
    rom_max_rad: float = 0.05
    rom_margin_rad: float = 0.05
    velocity_limit_rad_s: float = 8.0
    tracking_error_limit_rad: float = 0.8
    feedback_timeout_s: float = 0.01
    max_missed_streak: int = 10
    damping_nm_s_rad: float = 2.0
    damping_torque_max_nm: float = 5.0
    ramp_s: float = 0.02
    damping_s: float = 0.2
    estop_damping_s: float = 0.01
    estop_ramp_s: float = 0.005

    def __post_init__(self) -> None:
        if not self.rom_min_rad < self.rom_max_rad:
            raise ParameterError("rom_min_rad", f"must be below rom_max_rad ({self.rom_min_rad} >= {self.rom_max_rad})")
        require_non_negative("rom_margin_rad", self.rom_margin_rad)
        require_positive("velocity_limit_rad_s", self.velocity_limit_rad_s)
        require_positive("tracking_error_limit_rad", self.tracking_error_limit_rad)
        require_positive("feedback_timeout_s", self.feedback_timeout_s)
        if not isinstance(self.max_missed_streak, int) or self.max_missed_streak < 1:
            raise ParameterError("max_missed_streak", f"must be a positive integer, got {self.max_missed_streak!r}")
        require_non_negative("damping_nm_s_rad", self.damping_nm_s_rad)
        require_non_negative("damping_torque_max_nm", self.damping_torque_max_nm)
        require_positive("ramp_s", self.ramp_s)
        require_non_negative("damping_s", self.damping_s)
        require_non_negative("estop_damping_s", self.estop_damping_s)
        require_positive("estop_ramp_s", self.estop_ramp_s)

    def safe_stop_duration_s(self, estop: bool = False) -> float:
        """Time from a trip to zero torque (the motor leaves active mode at the next tick)."""
        if estop:
            return 2 * self.estop_ramp_s + self.estop_damping_s
        return 2 * self.ramp_s + self.damping_s

    def with_updates(self, **changes: Any) -> SafetyLimits:
        """A validated copy with some fields changed."""
        return replace(self, **changes)


class SafetySupervisor:
    """Per-tick safety checks and the safe-stop torque profile.

    Args:
        limits: The limits to enforce.
        fault_name: Names a motor error code (the actuator backend's own codes).

    Concurrency: used by the control loop thread only.
    """

    def __init__(self, limits: SafetyLimits, *, fault_name: Callable[[int], str] = lambda code: f"code {code}") -> None:
        self.limits = limits
        self._fault_name = fault_name
        self.tripped = False
        self.reason = ""
        self.estop = False
        self._trip_time_s = 0.0
        self._torque_at_trip_nm = 0.0
        self._last_fresh_s: float | None = None

    def start_check(self, angle_rad: float) -> str | None:
        """Reason to refuse a start at ``angle_rad``, or None when it may start."""
        lim = self.limits
        if not math.isfinite(angle_rad):
            return f"measured angle is not finite ({angle_rad})"
        if angle_rad < lim.rom_min_rad or angle_rad > lim.rom_max_rad:
            return (
                f"measured angle {angle_rad:.3f} rad is outside the range of motion "
                f"[{lim.rom_min_rad:.3f}, {lim.rom_max_rad:.3f}] rad"
            )
        return None

    def check(
        self,
        now_s: float,
        angle_rad: float,
        velocity_rad_s: float,
        fresh: bool,
        error_code: int,
        q_des_rad: float,
        torque_nm: float,
        gains_sum: float,
        missed_streak: int,
        *,
        reading_time_s: float | None = None,
    ) -> str | None:
        """Run every check; return the first failing one's reason (None when all pass).

        ``reading_time_s`` is when the reading was taken (``time.monotonic()``, as
        ``ActuatorReading.timestamp_s``); the feedback's age is counted from the last
        fresh reading's time, so an old reading counts as stale even when it is the
        newest one (the first reading of a session, taken when the motor was enabled).
        """
        lim = self.limits
        if fresh or self._last_fresh_s is None:
            self._last_fresh_s = now_s if reading_time_s is None else min(reading_time_s, now_s)
        if now_s - self._last_fresh_s > lim.feedback_timeout_s:
            return f"feedback stale for {1000 * (now_s - self._last_fresh_s):.1f} ms"
        if not (math.isfinite(angle_rad) and math.isfinite(velocity_rad_s)):
            return f"non-finite feedback (angle {angle_rad}, velocity {velocity_rad_s})"
        if not (math.isfinite(q_des_rad) and math.isfinite(torque_nm) and math.isfinite(gains_sum)):
            return f"non-finite controller values (target {q_des_rad}, torque {torque_nm}, gains {gains_sum})"
        if error_code:
            return f"motor error {error_code} ({self._fault_name(error_code)})"
        if angle_rad < lim.rom_min_rad - lim.rom_margin_rad or angle_rad > lim.rom_max_rad + lim.rom_margin_rad:
            return (
                f"angle {angle_rad:.3f} rad left the range of motion "
                f"[{lim.rom_min_rad:.3f}, {lim.rom_max_rad:.3f}] rad (margin {lim.rom_margin_rad} rad)"
            )
        if abs(velocity_rad_s) > lim.velocity_limit_rad_s:
            shown = exceeding(velocity_rad_s, lim.velocity_limit_rad_s, 2)
            return f"velocity {shown} rad/s above the limit {lim.velocity_limit_rad_s} rad/s"
        error = q_des_rad - angle_rad
        if abs(error) > lim.tracking_error_limit_rad:
            shown = exceeding(error, lim.tracking_error_limit_rad, 3)
            return f"tracking error {shown} rad above the limit {lim.tracking_error_limit_rad} rad"
        if missed_streak >= lim.max_missed_streak:
            return f"{missed_streak} deadlines missed in a row (limit {lim.max_missed_streak})"
        return None

    def trip(self, reason: str, now_s: float, last_torque_nm: float, *, estop: bool = False) -> bool:
        """Start the safe stop; False when one is already under way (the first reason stays)."""
        if self.tripped:
            if estop and not self.estop:
                # An e-stop during a slower safe stop restarts it on the short profile,
                # from the torque being commanded now.
                self.estop = True
                self._trip_time_s = now_s
                self._torque_at_trip_nm = last_torque_nm if math.isfinite(last_torque_nm) else 0.0
            return False
        self.tripped = True
        self.reason = reason
        self.estop = estop
        self._trip_time_s = now_s
        self._torque_at_trip_nm = last_torque_nm if math.isfinite(last_torque_nm) else 0.0
        return True

    def safe_stop_torque(self, now_s: float, velocity_rad_s: float) -> tuple[float, bool]:
        """Torque of the safe stop at ``now_s`` and whether the stop has finished."""
        lim = self.limits
        elapsed = now_s - self._trip_time_s
        if math.isfinite(velocity_rad_s):
            damp = -lim.damping_nm_s_rad * velocity_rad_s
            cap = lim.damping_torque_max_nm
            damp = cap if damp > cap else (-cap if damp < -cap else damp)
        else:
            damp = 0.0
        hold = lim.estop_damping_s if self.estop else lim.damping_s
        ramp = lim.estop_ramp_s if self.estop else lim.ramp_s
        if elapsed < ramp:
            s = elapsed / ramp
            return (1.0 - s) * self._torque_at_trip_nm + s * damp, False
        if elapsed < ramp + hold:
            return damp, False
        if elapsed < 2 * ramp + hold:
            s = (elapsed - ramp - hold) / ramp
            return (1.0 - s) * damp, False
        return 0.0, True
