"""The pendulum-test protocol: its parameters and the phase logic, as pure functions.

One trial has four phases (:class:`PendulumPhase`):

1. ``LIFT``: the relaxed shank is raised under control from its rest angle to the
   start angle near extension, along a minimum-jerk path whose peak speed is bounded
   (``max_lift_speed_rad_s``); torque = PD on the path + gravity/stiffness
   feed-forward of the current model.
2. ``HOLD``: the same control holds the start angle for ``hold_s``.
3. ``RELEASE``: zero commanded torque (authority 0). The phase ends when the swing has
   settled (see :mod:`control_core.pendulum.settle`) after at least ``min_release_s``,
   or after ``max_release_s``.
4. ``RETURN``: control comes back (authority ramped from 0 to 1 over
   ``return_ramp_s``, so the torque is continuous), the leg is taken back to the rest
   angle measured before the first lift, then left quiet for ``rest_s``.

After the last trial the phase is ``DONE`` (hold at rest with full authority; the
runner then ends the session with its own wind-down).

The functions here depend only on (protocol, phase, time in phase, measured state):
the real-time loop and the offline simulator run the same code
(:func:`control_core.pendulum.controller.pendulum_step`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import asdict, dataclass, replace
from typing import Any

from control_core.angles import angle_text, angle_words
from control_core.safety import SafetyLimits
from control_core.trajectories import min_jerk_shape
from control_core.validation import ParameterError, require_non_negative, require_ordered, require_positive

MIN_JERK_PEAK_SPEED = 1.875
"""Peak speed of a minimum-jerk move, in units of distance / move time."""


class PendulumPhase(enum.IntEnum):
    """Phase of a pendulum trial (0 is kept for "not in a pendulum protocol")."""

    LIFT = 1
    HOLD = 2
    RELEASE = 3
    RETURN = 4
    DONE = 5


@dataclass(frozen=True, slots=True)
class PendulumProtocol:
    """Parameters of a pendulum-test session.

    Attributes:
        start_angle_rad: Angle the shank is lifted to and released from (near full
            extension, q = 0).
        max_lift_speed_rad_s: Bound on the peak speed of the lift and return moves.
        min_move_time_s: Shortest lift or return move.
        hold_s: Hold at the start angle before the release.
        min_release_s: Release time before settling may end the phase.
        max_release_s: Longest release.
        settle_speed_rad_s: Magnitude of the filtered q' below which the leg counts
            as quiet.
        settle_angle_rad: Largest angle change while quiet.
        settle_time_s: How long the leg must stay quiet to count as settled.
        settle_filter_s: Time constant of the q' low-pass used by the settle test.
        return_ramp_s: Ramp of the torque authority at the start of the return.
        rest_s: Quiet time at rest after the return, before the next trial.
        trials: Number of trials (1-10).
        kp_nm_rad: Proportional gain of the lift/hold/return control.
        kd_nm_s_rad: Derivative gain of that control.
        swing_min_rad: Lowest angle the free swing may reach (the range of motion the
            supervisor must allow during the test: a relaxed leg swings well past
            hanging, about 1.3-1.6 times the start-to-rest amplitude).
        swing_max_rad: Highest angle allowed during the test.
        max_swing_speed_rad_s: Velocity limit during the test (a free fall from
            extension reaches about 7 rad/s).
    """

    start_angle_rad: float = -0.15
    max_lift_speed_rad_s: float = 1.5
    min_move_time_s: float = 1.0
    hold_s: float = 1.0
    min_release_s: float = 2.0
    max_release_s: float = 10.0
    settle_speed_rad_s: float = 0.05
    settle_angle_rad: float = 0.005
    settle_time_s: float = 0.5
    settle_filter_s: float = 0.2
    return_ramp_s: float = 0.2
    rest_s: float = 1.0
    trials: int = 3
    kp_nm_rad: float = 60.0
    kd_nm_s_rad: float = 3.0
    swing_min_rad: float = -2.5
    swing_max_rad: float = 0.1
    max_swing_speed_rad_s: float = 12.0

    def __post_init__(self) -> None:
        require_ordered("swing", self.swing_min_rad, self.swing_max_rad)
        if not self.swing_min_rad < self.start_angle_rad < self.swing_max_rad:
            raise ParameterError(
                "start_angle_rad",
                f"must lie inside the swing range, {angle_words(self.swing_max_rad)} to "
                f"{angle_words(self.swing_min_rad)}; got {angle_text(self.start_angle_rad)}",
            )
        for name in ("max_lift_speed_rad_s", "min_move_time_s", "max_release_s", "settle_speed_rad_s"):
            require_positive(name, getattr(self, name))
        for name in ("settle_angle_rad", "settle_time_s", "settle_filter_s", "kp_nm_rad", "max_swing_speed_rad_s"):
            require_positive(name, getattr(self, name))
        for name in ("hold_s", "min_release_s", "return_ramp_s", "rest_s", "kd_nm_s_rad"):
            require_non_negative(name, getattr(self, name))
        if self.min_release_s > self.max_release_s:
            raise ParameterError("min_release_s", f"must not exceed max_release_s ({self.max_release_s})")
        if isinstance(self.trials, bool) or not isinstance(self.trials, int) or not 1 <= self.trials <= 10:
            raise ParameterError("trials", f"must be an integer in [1, 10], got {self.trials!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (accepted back by ``PendulumProtocol(**d)``)."""
        return asdict(self)

    def safety_limits(self, base: SafetyLimits) -> SafetyLimits:
        """``base`` with the range of motion and velocity limit of the swing."""
        return replace(
            base,
            rom_min_rad=self.swing_min_rad,
            rom_max_rad=self.swing_max_rad,
            velocity_limit_rad_s=max(base.velocity_limit_rad_s, self.max_swing_speed_rad_s),
        )


def move_time_s(protocol: PendulumProtocol, from_rad: float, to_rad: float) -> float:
    """Duration of a lift or return move: bounded peak speed, at least ``min_move_time_s``."""
    return max(protocol.min_move_time_s, MIN_JERK_PEAK_SPEED * abs(to_rad - from_rad) / protocol.max_lift_speed_rad_s)


def phase_target(
    protocol: PendulumProtocol,
    phase: PendulumPhase,
    t_in_phase_s: float,
    from_angle_rad: float,
    rest_angle_rad: float,
    angle_rad: float,
) -> tuple[float, float]:
    """Target angle and velocity of a phase.

    Args:
        protocol: The protocol.
        phase: Current phase.
        t_in_phase_s: Time since the phase began.
        from_angle_rad: Measured angle when the phase began.
        rest_angle_rad: Rest angle measured before the first lift.
        angle_rad: Measured angle now (the release has no target: it follows the leg,
            so the tracking error stays zero).

    Returns:
        ``(q_des_rad, qd_des_rad_s)``.
    """
    if phase is PendulumPhase.LIFT:
        end = protocol.start_angle_rad
    elif phase is PendulumPhase.HOLD:
        return protocol.start_angle_rad, 0.0
    elif phase is PendulumPhase.RELEASE:
        return angle_rad, 0.0
    elif phase is PendulumPhase.RETURN:
        end = rest_angle_rad
    else:
        return rest_angle_rad, 0.0
    duration = move_time_s(protocol, from_angle_rad, end)
    s, ds = min_jerk_shape(t_in_phase_s / duration)
    return from_angle_rad + (end - from_angle_rad) * s, (end - from_angle_rad) * ds / duration


def phase_authority(protocol: PendulumProtocol, phase: PendulumPhase, t_in_phase_s: float) -> float:
    """Share of the control torque applied in a phase, in [0, 1] (0 during the release)."""
    if phase is PendulumPhase.RELEASE:
        return 0.0
    if phase is PendulumPhase.RETURN and protocol.return_ramp_s > 0.0:
        return min(1.0, max(0.0, t_in_phase_s / protocol.return_ramp_s))
    return 1.0


def phase_finished(
    protocol: PendulumProtocol,
    phase: PendulumPhase,
    t_in_phase_s: float,
    from_angle_rad: float,
    rest_angle_rad: float,
    settled: bool,
) -> bool:
    """Whether a phase has ended (``settled`` is the release's settle test, see settle.py)."""
    if phase is PendulumPhase.LIFT:
        return t_in_phase_s >= move_time_s(protocol, from_angle_rad, protocol.start_angle_rad)
    if phase is PendulumPhase.HOLD:
        return t_in_phase_s >= protocol.hold_s
    if phase is PendulumPhase.RELEASE:
        if t_in_phase_s >= protocol.max_release_s:
            return True
        return settled and t_in_phase_s >= protocol.min_release_s
    if phase is PendulumPhase.RETURN:
        return t_in_phase_s >= move_time_s(protocol, from_angle_rad, rest_angle_rad) + protocol.rest_s
    return False


def next_phase(phase: PendulumPhase, trial: int, trials: int) -> tuple[PendulumPhase, int]:
    """Phase and 0-based trial index that follow the end of ``phase`` in ``trial``."""
    if phase is PendulumPhase.RETURN:
        return (PendulumPhase.LIFT, trial + 1) if trial + 1 < trials else (PendulumPhase.DONE, trial)
    if phase is PendulumPhase.DONE:
        return phase, trial
    return PendulumPhase(phase + 1), trial


def feasible_start_angle_rad(
    protocol: PendulumProtocol,
    gravity_torque_nm: float,
    stiffness_nm_rad: float,
    rest_angle_rad: float,
    torque_limit_nm: float,
    *,
    max_fraction: float = 0.8,
) -> float:
    """The protocol's start angle, lowered when holding it would need too much torque.

    Holding the shank at q needs ``tau_g cos q + K (q - q_r)``; a heavy leg near
    extension may need more than the actuator gives. Returns the most extended angle,
    not above ``protocol.start_angle_rad``, whose holding torque is at most
    ``max_fraction * torque_limit_nm`` (searched down to -pi/2 + 0.2 rad).

    Raises:
        ParameterError: Even -pi/2 + 0.2 rad needs more torque than allowed.
    """
    budget = max_fraction * torque_limit_nm
    lowest = -0.5 * math.pi + 0.2
    q = protocol.start_angle_rad
    while q >= lowest:
        if gravity_torque_nm * math.cos(q) + stiffness_nm_rad * (q - rest_angle_rad) <= budget:
            return q
        q -= 0.01
    raise ParameterError(
        "start_angle_rad", f"no start straighter than {angle_text(lowest)} can be held with {budget:.1f} N m"
    )
