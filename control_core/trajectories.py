"""Desired knee-angle trajectories and their check against a subject's limits.

Every trajectory is a frozen dataclass with ``position(t_s)`` and ``velocity(t_s)``
(scalar, cheap enough to call at every tick) and a ``duration_s``. Kinds:

- ``sine``: q_d = c + A sin(2 pi t / P), the paper's tracking test (c = -0.8 rad,
  A = 0.6 rad, P = 1 s keeps the motion within [-1.4, -0.2] rad).
- ``safety_step``: the same sine until ``switch_time_s``, then a constant (paper's
  safety test: 2.5 s, then -0.2 rad, a 0.6 rad jump). The jump is intended: it is the
  only discontinuity the check lets through, and only for this kind.
- ``hold``: a constant angle.
- ``min_jerk``: minimum-jerk point-to-point motion (Flash & Hogan), then hold.
- :class:`FadeIn` wraps any of them so a session starts from the current angle: the
  target blends from the start angle to the inner trajectory with a minimum-jerk weight
  over ``fade_s``, so there is no jump at start.

:func:`check_trajectory` samples a trajectory and refuses it when it leaves the
subject's range of motion or asks for more than the velocity limit, saying where.
"""

from __future__ import annotations

import enum
import math
from dataclasses import asdict, dataclass
from typing import Any, Literal, Protocol

from control_core.validation import ParameterError, require_finite, require_non_negative, require_positive

TWO_PI = 2.0 * math.pi


class TrajectoryKind(enum.StrEnum):
    """The kinds of exercise trajectory."""

    SINE = "sine"
    SAFETY_STEP = "safety_step"
    HOLD = "hold"
    MIN_JERK = "min_jerk"


class Trajectory(Protocol):
    """A desired angle as a function of session time."""

    @property
    def kind(self) -> str: ...

    @property
    def duration_s(self) -> float: ...

    def position(self, t_s: float) -> float: ...

    def velocity(self, t_s: float) -> float: ...

    def sampling_windows(self, from_s: float) -> list[Window]: ...


Window = tuple[float, float]
"""A closed interval of session time (s)."""


@dataclass(frozen=True, slots=True)
class Sine:
    """q_d = centre + amplitude sin(2 pi t / period).

    The defaults are a clinician's round numbers: 45 deg of flexion, +-35 deg.
    """

    centre_rad: float = -math.radians(45.0)
    amplitude_rad: float = math.radians(35.0)
    period_s: float = 1.0
    duration_s: float = 10.0
    kind: str = "sine"

    def __post_init__(self) -> None:
        require_finite("centre_rad", self.centre_rad)
        require_non_negative("amplitude_rad", self.amplitude_rad)
        require_positive("period_s", self.period_s)
        require_positive("duration_s", self.duration_s)

    def position(self, t_s: float) -> float:
        return self.centre_rad + self.amplitude_rad * math.sin(TWO_PI * t_s / self.period_s)

    def velocity(self, t_s: float) -> float:
        w = TWO_PI / self.period_s
        return self.amplitude_rad * w * math.cos(w * t_s)

    def sampling_windows(self, from_s: float) -> list[Window]:
        """One period from ``from_s`` shows every angle and speed of what follows."""
        return [(from_s, min(self.duration_s, from_s + self.period_s)), (self.duration_s, self.duration_s)]


@dataclass(frozen=True, slots=True)
class SafetyStep:
    """The sine until ``switch_time_s``, then the constant ``final_rad``."""

    centre_rad: float = -0.8
    amplitude_rad: float = 0.6
    period_s: float = 1.0
    switch_time_s: float = 2.5
    final_rad: float = -0.2
    duration_s: float = 5.0
    kind: str = "safety_step"

    def __post_init__(self) -> None:
        require_finite("centre_rad", self.centre_rad)
        require_non_negative("amplitude_rad", self.amplitude_rad)
        require_positive("period_s", self.period_s)
        require_non_negative("switch_time_s", self.switch_time_s)
        require_finite("final_rad", self.final_rad)
        require_positive("duration_s", self.duration_s)

    def position(self, t_s: float) -> float:
        if t_s >= self.switch_time_s:
            return self.final_rad
        return self.centre_rad + self.amplitude_rad * math.sin(TWO_PI * t_s / self.period_s)

    def velocity(self, t_s: float) -> float:
        if t_s >= self.switch_time_s:
            return 0.0
        w = TWO_PI / self.period_s
        return self.amplitude_rad * w * math.cos(w * t_s)

    def sampling_windows(self, from_s: float) -> list[Window]:
        """A period of the sine (before the switch), then the constant."""
        after = max(from_s, self.switch_time_s)
        windows = [(after, after), (self.duration_s, self.duration_s)]
        if from_s < self.switch_time_s:
            windows.insert(0, (from_s, min(self.switch_time_s, from_s + self.period_s)))
        return windows


@dataclass(frozen=True, slots=True)
class Hold:
    """A constant angle (by default 45 deg of flexion)."""

    angle_rad: float = -math.radians(45.0)
    duration_s: float = 10.0
    kind: str = "hold"

    def __post_init__(self) -> None:
        require_finite("angle_rad", self.angle_rad)
        require_positive("duration_s", self.duration_s)

    def position(self, t_s: float) -> float:
        return self.angle_rad

    def velocity(self, t_s: float) -> float:
        return 0.0

    def sampling_windows(self, from_s: float) -> list[Window]:
        """A constant: one sample."""
        return [(from_s, from_s)]


def min_jerk_shape(tau: float) -> tuple[float, float]:
    """Minimum-jerk blend s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and ds/dtau on [0, 1].

    s never exceeds 1: the polynomial, rounded, does by up to 2e-15 just before tau = 1,
    and a motion ending on the range's edge would then be taken for leaving it.
    """
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0
    t2 = tau * tau
    return min(1.0, t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)), 30.0 * t2 * (1.0 - 2.0 * tau + t2)


@dataclass(frozen=True, slots=True)
class MinimumJerk:
    """Minimum-jerk motion from ``start_rad`` to ``end_rad`` over ``move_time_s``.

    Starts at ``start_time_s`` and holds ``end_rad`` afterwards. Its peak speed is
    1.875 |end - start| / move_time.
    """

    start_rad: float = -math.radians(70.0)
    end_rad: float = -math.radians(25.0)
    move_time_s: float = 2.0
    start_time_s: float = 0.0
    duration_s: float = 4.0
    kind: str = "min_jerk"

    def __post_init__(self) -> None:
        require_finite("start_rad", self.start_rad)
        require_finite("end_rad", self.end_rad)
        require_positive("move_time_s", self.move_time_s)
        require_non_negative("start_time_s", self.start_time_s)
        require_positive("duration_s", self.duration_s)

    def position(self, t_s: float) -> float:
        s, _ = min_jerk_shape((t_s - self.start_time_s) / self.move_time_s)
        return self.start_rad + (self.end_rad - self.start_rad) * s

    def velocity(self, t_s: float) -> float:
        _, ds = min_jerk_shape((t_s - self.start_time_s) / self.move_time_s)
        return (self.end_rad - self.start_rad) * ds / self.move_time_s

    def sampling_windows(self, from_s: float) -> list[Window]:
        """The move (constant before and after it)."""
        move = (max(from_s, self.start_time_s), min(self.duration_s, self.start_time_s + self.move_time_s))
        windows = [(from_s, from_s), (self.duration_s, self.duration_s)]
        if move[0] <= move[1]:
            windows.insert(1, move)
        return windows


@dataclass(frozen=True, slots=True)
class FadeIn:
    """Blend from ``start_angle_rad`` into ``inner`` over ``fade_s`` (no jump at start).

    q(t) = q0 + s(t / fade) (q_inner(t) - q0), s the minimum-jerk blend.
    """

    inner: Sine | SafetyStep | Hold | MinimumJerk
    start_angle_rad: float
    fade_s: float = 1.0

    def __post_init__(self) -> None:
        require_finite("start_angle_rad", self.start_angle_rad)
        require_non_negative("fade_s", self.fade_s)

    @property
    def kind(self) -> str:
        return self.inner.kind

    @property
    def duration_s(self) -> float:
        return self.inner.duration_s

    def position(self, t_s: float) -> float:
        q_in = self.inner.position(t_s)
        if self.fade_s <= 0.0 or t_s >= self.fade_s:
            return q_in
        s, _ = min_jerk_shape(t_s / self.fade_s)
        return self.start_angle_rad + s * (q_in - self.start_angle_rad)

    def velocity(self, t_s: float) -> float:
        if self.fade_s <= 0.0 or t_s >= self.fade_s:
            return self.inner.velocity(t_s)
        s, ds = min_jerk_shape(t_s / self.fade_s)
        q_in = self.inner.position(t_s)
        return ds / self.fade_s * (q_in - self.start_angle_rad) + s * self.inner.velocity(t_s)

    def fading(self, t_s: float) -> bool:
        """True while the blend is still under way."""
        return t_s < self.fade_s

    def sampling_windows(self, from_s: float) -> list[Window]:
        """The blend, then the inner trajectory's windows after it."""
        end = min(self.fade_s, self.duration_s)
        windows = [(from_s, end)] if from_s < end else []
        return windows + self.inner.sampling_windows(max(from_s, end))


TRAJECTORY_KINDS: dict[str, type[Sine] | type[SafetyStep] | type[Hold] | type[MinimumJerk]] = {
    TrajectoryKind.SINE: Sine,
    TrajectoryKind.SAFETY_STEP: SafetyStep,
    TrajectoryKind.HOLD: Hold,
    TrajectoryKind.MIN_JERK: MinimumJerk,
}

BaseTrajectory = Sine | SafetyStep | Hold | MinimumJerk


def make_trajectory(kind: str, **params: Any) -> BaseTrajectory:
    """Build a trajectory from its kind name and parameters (e.g. from JSON)."""
    try:
        cls = TRAJECTORY_KINDS[kind]
    except KeyError:
        raise ParameterError("kind", f"unknown trajectory {kind!r}; known: {', '.join(TRAJECTORY_KINDS)}") from None
    params.pop("kind", None)
    try:
        return cls(**params)
    except TypeError as exc:
        raise ParameterError("trajectory", f"bad parameters for {kind}: {exc}") from None


def trajectory_dict(traj: BaseTrajectory) -> dict[str, Any]:
    """Plain-JSON form (``kind`` plus parameters) accepted by :func:`make_trajectory`."""
    return asdict(traj)


LimitBroken = Literal["not_finite", "rom_min", "rom_max", "velocity"]
"""Which limit a trajectory breaks."""


class TrajectoryLimitError(ParameterError):
    """A trajectory leaves the range of motion or exceeds the velocity limit.

    Attributes:
        limit: Which limit: ``rom_min`` / ``rom_max`` (the range of motion's lower or
            upper end), ``velocity``, or ``not_finite``.
        t_s: First time at which it does.
        value: The offending angle (rad) or speed (rad/s).
    """

    def __init__(self, field: str, reason: str, limit: LimitBroken, t_s: float, value: float) -> None:
        super().__init__(field, reason)
        self.limit: LimitBroken = limit
        self.t_s = t_s
        self.value = value


def check_trajectory(
    traj: Trajectory,
    rom_min_rad: float,
    rom_max_rad: float,
    velocity_limit_rad_s: float,
    *,
    step_s: float = 0.002,
    field_prefix: str = "trajectory",
) -> None:
    """Refuse a trajectory that leaves [rom_min, rom_max] or exceeds the speed limit.

    Samples every ``step_s`` (and at each end) over the trajectory's sampling windows:
    the intervals that show every angle and speed it reaches (one period of a sine, the
    move of a minimum-jerk motion, the blend of a fade-in), so a one-hour exercise is
    checked as fast as a ten-second one. The safety step's intended jump is not a
    velocity: its velocity is checked on both sides of it.

    Raises:
        TrajectoryLimitError: With the first time and value where a limit is broken.
    """
    for t in _sample_times(traj, step_s):
        _check_at(traj, t, rom_min_rad, rom_max_rad, velocity_limit_rad_s, field_prefix)


def _sample_times(traj: Trajectory, step_s: float) -> list[float]:
    times: list[float] = []
    for lo, hi in traj.sampling_windows(0.0):
        n = max(0, math.ceil((hi - lo) / step_s))
        times.extend(min(lo + i * step_s, hi) for i in range(n + 1))
    return times


def _check_at(traj: Trajectory, t: float, rom_min_rad: float, rom_max_rad: float, v_max: float, prefix: str) -> None:
    q = traj.position(t)
    if not math.isfinite(q):
        raise TrajectoryLimitError(prefix, f"is not finite at t = {t:.3f} s", "not_finite", t, q)
    if q < rom_min_rad or q > rom_max_rad:
        side = "below the minimum" if q < rom_min_rad else "above the maximum"
        raise TrajectoryLimitError(
            prefix,
            f"leaves the range of motion [{rom_min_rad:.3f}, {rom_max_rad:.3f}] rad at t = {t:.3f} s: "
            f"{q:.3f} rad is {side}",
            "rom_min" if q < rom_min_rad else "rom_max",
            t,
            q,
        )
    v = traj.velocity(t)
    if abs(v) > v_max:
        raise TrajectoryLimitError(
            prefix,
            f"asks for {abs(v):.2f} rad/s at t = {t:.3f} s, above the velocity limit {v_max:.2f} rad/s",
            "velocity",
            t,
            v,
        )
