"""How a session begins and ends under control: torque authority and the wind-down to rest.

On a real leg nothing may jolt, so the controller's torque is never switched on or off
at once:

- **Start.** The law's output is blended in over ``authority_fade_s``
  (:func:`authority_fade_in`: a minimum-jerk weight from 0 to 1), on top of the
  trajectory's own fade-in from the measured angle.
- **End of an exercise** (it completed, or the operator stopped it): the leg is brought
  to its resting posture and only then is the torque released (:func:`plan_wind_down`):

  1. *brake*: from the desired angle and speed when the ending starts, a quintic to a
     standstill (zero speed and acceleration) with a peak deceleration of about
     1.5 x ``brake_accel_rad_s2`` (skipped when the target is already still);
  2. *move*: a minimum-jerk move to ``rest_angle_rad`` whose peak speed is at most
     ``move_speed_rad_s`` (and which lasts at least ``min_move_s``);
  3. *hold* the rest posture for ``hold_s``;
  4. *release*: the law keeps holding the posture while its torque authority goes from
     1 to 0 over ``release_s`` (minimum-jerk weight), so the leg settles into its
     passive rest without a drop.

Faults and the e-stop do not wind down: they keep the supervisor's one safe stop.
Everything here is a pure function of time since the phase began.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from control_core.trajectories import min_jerk_shape
from control_core.validation import ParameterError, require_finite, require_non_negative, require_positive


def authority_fade_in(t_s: float, fade_s: float) -> float:
    """Share of the law's torque applied ``t_s`` after the start (0 to 1)."""
    if fade_s <= 0.0 or t_s >= fade_s:
        return 1.0
    return min_jerk_shape(t_s / fade_s)[0]


@dataclass(frozen=True, slots=True)
class WindDownParams:
    """How an exercise ends: the resting posture, and how it is reached and released.

    Attributes:
        rest_angle_rad: The resting posture (per subject, inside the range of motion);
            None: where the leg was when the session started.
        move_speed_rad_s: Peak speed of the move to the resting posture.
        min_move_s: Shortest move.
        brake_accel_rad_s2: Deceleration scale of the braking stage.
        hold_s: Hold at the resting posture before the release.
        release_s: Duration of the torque release.
    """

    rest_angle_rad: float | None = None
    move_speed_rad_s: float = 0.5
    min_move_s: float = 0.5
    brake_accel_rad_s2: float = 15.0
    hold_s: float = 0.5
    release_s: float = 1.0

    def __post_init__(self) -> None:
        if self.rest_angle_rad is not None:
            require_finite("rest_angle_rad", self.rest_angle_rad)
        require_positive("move_speed_rad_s", self.move_speed_rad_s)
        require_non_negative("min_move_s", self.min_move_s)
        require_positive("brake_accel_rad_s2", self.brake_accel_rad_s2)
        require_non_negative("hold_s", self.hold_s)
        require_positive("release_s", self.release_s)


def _quintic_stop(q0: float, v0: float, duration_s: float) -> tuple[float, ...]:
    """Coefficients of x(t) from (q0, v0, 0) to (q0 + v0 T / 2, 0, 0) over T (monotonic)."""
    t = duration_s
    dq = 0.5 * v0 * t
    # x = q0 + v0 t + c3 t^3 + c4 t^4 + c5 t^5 with x(T) = q0 + dq, x'(T) = 0, x''(T) = 0.
    rest = dq - v0 * t
    c3 = (10.0 * rest + 4.0 * v0 * t) / t**3
    c4 = (-15.0 * rest - 7.0 * v0 * t) / t**4
    c5 = (6.0 * rest + 3.0 * v0 * t) / t**5
    return q0, v0, 0.0, c3, c4, c5


@dataclass(frozen=True, slots=True)
class WindDown:
    """A planned ending; times are seconds since it began.

    Attributes:
        start_rad: Desired angle when it began.
        stop_rad: Where the braking stage comes to rest.
        rest_rad: The resting posture.
        brake_s, move_s, hold_s, release_s: Durations of the four stages.
    """

    start_rad: float
    stop_rad: float
    rest_rad: float
    brake_s: float
    move_s: float
    hold_s: float
    release_s: float
    _brake: tuple[float, ...] = ()

    @property
    def release_start_s(self) -> float:
        """When the torque release begins."""
        return self.brake_s + self.move_s + self.hold_s

    @property
    def duration_s(self) -> float:
        """When the torque is fully released."""
        return self.release_start_s + self.release_s

    def position(self, t_s: float) -> float:
        """Desired angle."""
        if t_s < self.brake_s:
            c = self._brake
            return c[0] + t_s * (c[1] + t_s * (c[2] + t_s * (c[3] + t_s * (c[4] + t_s * c[5]))))
        s, _ = min_jerk_shape((t_s - self.brake_s) / self.move_s) if self.move_s > 0 else (1.0, 0.0)
        return self.stop_rad + (self.rest_rad - self.stop_rad) * s

    def velocity(self, t_s: float) -> float:
        """Desired speed."""
        if t_s < self.brake_s:
            c = self._brake
            return c[1] + t_s * (2 * c[2] + t_s * (3 * c[3] + t_s * (4 * c[4] + t_s * 5 * c[5])))
        if self.move_s <= 0:
            return 0.0
        _, ds = min_jerk_shape((t_s - self.brake_s) / self.move_s)
        return (self.rest_rad - self.stop_rad) * ds / self.move_s

    def authority(self, t_s: float) -> float:
        """Share of the law's torque applied (1 until the release, then down to 0)."""
        into = t_s - self.release_start_s
        if into <= 0.0:
            return 1.0
        return 1.0 - min_jerk_shape(into / self.release_s)[0]


def plan_wind_down(
    params: WindDownParams, q0_rad: float, v0_rad_s: float, rom: tuple[float, float], start_angle_rad: float
) -> WindDown:
    """Plan the ending from the desired angle ``q0_rad`` and speed ``v0_rad_s`` now.

    The braking stage stops inside ``rom``: when the natural stopping point
    ``q0 + v0 T / 2`` would leave it, the stage is shortened to stop at its edge.
    Without a resting posture in ``params`` the leg returns to ``start_angle_rad``
    (kept inside ``rom``).

    Raises:
        ParameterError: The resting posture is outside ``rom``.
    """
    lo, hi = rom
    rest = params.rest_angle_rad
    if rest is None:
        rest = min(max(start_angle_rad, lo), hi)
    if not lo <= rest <= hi:
        raise ParameterError("rest_angle_rad", f"{rest:.3f} rad is outside the range of motion [{lo:.3f}, {hi:.3f}]")
    brake_s = abs(v0_rad_s) / params.brake_accel_rad_s2 if math.isfinite(v0_rad_s) else 0.0
    stop = q0_rad + 0.5 * v0_rad_s * brake_s
    if brake_s > 0.0 and not lo <= stop <= hi:
        stop = min(max(stop, lo), hi)
        brake_s = max(2.0 * (stop - q0_rad) / v0_rad_s, 0.0)
    if brake_s <= 1e-6:
        brake_s, stop = 0.0, q0_rad
    coefficients = _quintic_stop(q0_rad, v0_rad_s, brake_s) if brake_s > 0.0 else ()
    move_s = max(1.875 * abs(rest - stop) / params.move_speed_rad_s, params.min_move_s)
    return WindDown(q0_rad, stop, rest, brake_s, move_s, params.hold_s, params.release_s, coefficients)
