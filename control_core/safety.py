"""The safety supervisor: per-tick checks and the one safe stop they all lead to.

Checks, every tick (:meth:`SafetySupervisor.check`): range of motion with a margin,
joint speed (over the last :data:`SPEED_WINDOW_CHECKS` checks), tracking error, feedback
missing or stale for longer than ``feedback_timeout_s``, non-finite numbers (angle,
velocity, target, controller torque, gains), a motor error code, a stall of the loop
longer than the leg allows, e-stop.

**Stalls.** When the computer stalls the loop, the motor keeps its last command until
the next one (an AK motor holds it; so does the simulated leg). What a stall may cost
is physical, so its limit is derived from the leg's state at the last command
(:meth:`SafetyLimits.stall_budget_s`): under a held command the knee accelerates at
most ``stall_acceleration_rad_s2`` (the torque limit, gravity, friction and stiffness
over the inertia: :func:`held_command_acceleration_rad_s2`), so a stall is tolerable
while, from the measured angle and speed, the knee can neither exceed the velocity
limit nor leave the range of motion and its margin before the next command; never
longer than ``max_stall_s``. A stall within that budget is ridden through (the loop
resynchronises on its schedule and records it); a longer one starts the safe stop
with a reason a therapist can act on. A leg that does not move between commands (the
simulated leg stepped one period per command) is given ``max_stall_s``. The loop's own
stall does not count as the motor's silence: the feedback age leaves it out.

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
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from control_core.validation import Domain, ParameterError, check_domains, require_positive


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


SPEED_WINDOW_CHECKS = 10
"""The speed the velocity check and the stall budget use is the angle's change over this many
checks (10 ms at 1 kHz), not one tick's difference: 5 mrad of encoder noise is 7 rad/s of noise
on a 1 ms difference (past a 12 rad/s limit within the first second), 0.7 rad/s over 10 ms. A
real overspeed is seen a few milliseconds later: the knee's acceleration is bounded."""
SPEED_WINDOW_S = 0.010
"""The shortest time the speed is taken over (the window before it has filled, and a floor)."""


def windowed_speed_rad_s(angle_rad: float, now_s: float, old_angle_rad: float, old_s: float) -> float:
    """The knee's speed from ``old_angle_rad`` at ``old_s`` to ``angle_rad`` at ``now_s``, over
    at least :data:`SPEED_WINDOW_S` (one definition for the supervisor and the batch kernels)."""
    return (angle_rad - old_angle_rad) / max(now_s - old_s, SPEED_WINDOW_S)


MAX_STALL_LIMIT_S = 1.0
"""Largest ``max_stall_s`` accepted: beyond it a stall is a hang (the parent's watchdog)."""
STALL_EVENT_S = 0.003
"""Ridden stalls from this long are recorded as events (shorter ones: the sample's flag)."""
STALL_RECOVERY_MAX_S = 0.2
"""Longest the torque after a ridden stall is slew-limited (then the law's own torque)."""
MAX_STALL_EVENTS = 100
"""At most this many stall events per session; the session's end counts all of them."""


def held_command_acceleration_rad_s2(
    *,
    inertia_kgm2: float,
    torque_limit_nm: float,
    gravity_torque_nm: float,
    coulomb_nm: float,
    stiffness_nm_rad: float,
    rom_span_rad: float,
) -> float:
    """Largest angular acceleration of the knee while the motor holds a command.

    The held command is at most the torque limit; gravity, Coulomb friction and the
    passive stiffness across the whole range of motion add their largest values, all in
    the same direction (viscous friction only slows the knee). A wearer's own torque is
    not modelled: :attr:`SafetyLimits.velocity_limit_rad_s` and the range checks stay on
    every tick.
    """
    require_positive("inertia_kgm2", inertia_kgm2)
    torque_nm = abs(torque_limit_nm) + abs(gravity_torque_nm) + abs(coulomb_nm) + abs(stiffness_nm_rad) * rom_span_rad
    return torque_nm / inertia_kgm2


def busy_reason(stall_s: float, budget_s: float, load: tuple[float, int] | None) -> str:
    """The ending of a session whose loop stalled beyond what the leg allows, in words."""
    machine = f" (load average {load[0]:.1f} on {load[1]} cores)" if load is not None else ""
    return (
        f"the computer was too busy{machine} to control the motor safely: it paused the control for "
        f"{1000 * stall_s:.0f} ms where the leg allowed {1000 * budget_s:.0f} ms; the leg was brought to rest; "
        "close other programs and start again"
    )


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """Limits the supervisor enforces.

    Attributes:
        rom_min_rad, rom_max_rad: Range of motion.
        rom_margin_rad: Tolerance beyond the range before tripping.
        velocity_limit_rad_s: Largest measured joint speed.
        tracking_error_limit_rad: Largest |q_des - q|.
        feedback_timeout_s: Longest time without fresh feedback (the loop's own stalls
            left out).
        max_stall_s: Longest stall of the loop ridden through, whatever the leg's state.
        stall_acceleration_rad_s2: Largest angular acceleration of the knee under a held
            command (see the module docstring); the planner derives it from the subject.
        stall_recovery_nm_s: After a ridden stall, how fast the torque written may move
            from the held command to the law's (so nothing jolts), until it reaches it.
        damping_nm_s_rad: D of the damping-only command.
        damping_torque_max_nm: Bound of the damping command.
        ramp_s: Duration of each ramp of the safe stop.
        damping_s: Damping hold of the safe stop.
        estop_damping_s: Damping hold after an e-stop (shorter).
        estop_ramp_s: Duration of each ramp after an e-stop.
    """

    rom_min_rad: float = field(default=-1.75, metadata=Domain(-math.pi, math.pi).metadata())
    rom_max_rad: float = field(default=0.05, metadata=Domain(-math.pi, math.pi).metadata())
    rom_margin_rad: float = field(default=0.05, metadata=Domain(0.0, 0.5).metadata())
    velocity_limit_rad_s: float = field(default=8.0, metadata=Domain(0.01, 30.0).metadata())
    tracking_error_limit_rad: float = field(default=0.8, metadata=Domain(0.001, math.pi).metadata())
    feedback_timeout_s: float = field(default=0.01, metadata=Domain(0.001, 1.0).metadata())
    max_stall_s: float = field(default=0.05, metadata=Domain(0.001, MAX_STALL_LIMIT_S).metadata())
    stall_acceleration_rad_s2: float = field(default=100.0, metadata=Domain(0.0, lo_open=True).metadata())
    stall_recovery_nm_s: float = field(default=500.0, metadata=Domain(0.0, lo_open=True).metadata())
    damping_nm_s_rad: float = field(default=2.0, metadata=Domain(0.0, 50.0).metadata())
    damping_torque_max_nm: float = field(default=5.0, metadata=Domain(0.0, 50.0).metadata())
    ramp_s: float = field(default=0.02, metadata=Domain(0.001, 2.0).metadata())
    damping_s: float = field(default=0.2, metadata=Domain(0.0, 5.0).metadata())
    estop_damping_s: float = field(default=0.01, metadata=Domain(0.0, 0.1).metadata())
    estop_ramp_s: float = field(default=0.005, metadata=Domain(0.001, 0.05).metadata())

    def __post_init__(self) -> None:
        check_domains(self)
        if not self.rom_min_rad < self.rom_max_rad:
            raise ParameterError("rom_min_rad", f"must be below rom_max_rad ({self.rom_min_rad} >= {self.rom_max_rad})")

    def stall_budget_s(self, angle_rad: float, velocity_rad_s: float) -> float:
        """The longest stall the leg tolerates from this state (see the module docstring).

        The knee starts at ``angle_rad`` and ``velocity_rad_s`` and accelerates at most
        ``stall_acceleration_rad_s2`` either way; the budget is the time until it could
        reach the velocity limit or the range of motion's edge plus its margin, capped at
        ``max_stall_s``. Zero when the state is not known (non-finite) or already beyond.
        """
        if not (math.isfinite(angle_rad) and math.isfinite(velocity_rad_s)):
            return 0.0
        a = self.stall_acceleration_rad_s2
        speed = abs(velocity_rad_s)
        budget = min(self.max_stall_s, (self.velocity_limit_rad_s - speed) / a)
        upper = self.rom_max_rad + self.rom_margin_rad - angle_rad
        lower = angle_rad - (self.rom_min_rad - self.rom_margin_rad)
        for room, toward in ((upper, max(velocity_rad_s, 0.0)), (lower, max(-velocity_rad_s, 0.0))):
            if room <= 0.0:
                return 0.0
            # toward * s + a s^2 / 2 = room
            budget = min(budget, (math.sqrt(toward * toward + 2.0 * a * room) - toward) / a)
        return max(budget, 0.0)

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
        leg_moves_in_stall: The leg moves while the loop stalls (a motor, a leg on the
            wall clock); False: it waits for the next command (given ``max_stall_s``).
        machine_load: The machine's load average and core count, for the reason of a
            stall trip (read only then); None: not known.

    Concurrency: used by the control loop thread only.
    """

    def __init__(
        self,
        limits: SafetyLimits,
        *,
        fault_name: Callable[[int], str] = lambda code: f"code {code}",
        leg_moves_in_stall: bool = True,
        machine_load: Callable[[], tuple[float, int] | None] = lambda: None,
    ) -> None:
        self.limits = limits
        self._fault_name = fault_name
        self._leg_moves_in_stall = leg_moves_in_stall
        self._machine_load = machine_load
        self.stall_budget_s = limits.max_stall_s
        """The longest stall the leg tolerates from the state at the last check."""
        self.tripped = False
        self.reason = ""
        self.estop = False
        self._trip_time_s = 0.0
        self._torque_at_trip_nm = 0.0
        self._last_fresh_s: float | None = None
        self._angles: deque[tuple[float, float]] = deque(maxlen=SPEED_WINDOW_CHECKS)
        """``(time, angle)`` of the last checks, for the windowed speed."""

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
        stall_s: float = 0.0,
        *,
        reading_time_s: float | None = None,
    ) -> str | None:
        """Run every check; return the first failing one's reason (None when all pass).

        ``stall_s`` is how much longer than a period the loop took since the last check
        (0 when it kept its deadlines); it is compared with :attr:`stall_budget_s`, the
        budget of the state at the last check, which is then renewed from this reading.

        ``reading_time_s`` is when the reading was taken (``time.monotonic()``, as
        ``ActuatorReading.timestamp_s``); the feedback's age is counted from the last
        fresh reading's time, so an old reading counts as stale even when it is the
        newest one (the first reading of a session, taken when the motor was enabled).
        The stall is left out of that age: the motor cannot answer a command not sent.
        """
        lim = self.limits
        if fresh or self._last_fresh_s is None:
            self._last_fresh_s = now_s if reading_time_s is None else min(reading_time_s, now_s)
        if stall_s > 0.0:
            if stall_s > self.stall_budget_s:
                return busy_reason(stall_s, self.stall_budget_s, self._machine_load())
            self._last_fresh_s = min(self._last_fresh_s + stall_s, now_s)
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
        old_s, old_angle_rad = self._angles[0] if self._angles else (now_s, angle_rad)
        self._angles.append((now_s, angle_rad))
        speed = windowed_speed_rad_s(angle_rad, now_s, old_angle_rad, old_s)
        if abs(speed) > lim.velocity_limit_rad_s:
            shown = exceeding(speed, lim.velocity_limit_rad_s, 2)
            return f"velocity {shown} rad/s above the limit {lim.velocity_limit_rad_s} rad/s"
        error = q_des_rad - angle_rad
        if abs(error) > lim.tracking_error_limit_rad:
            shown = exceeding(error, lim.tracking_error_limit_rad, 3)
            return f"tracking error {shown} rad above the limit {lim.tracking_error_limit_rad} rad"
        self.stall_budget_s = lim.stall_budget_s(angle_rad, speed) if self._leg_moves_in_stall else lim.max_stall_s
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
