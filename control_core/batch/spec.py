"""What one case of a batch is: the scalar parameters plus the device's non-idealities.

A :class:`BatchCase` holds the same frozen parameter dataclasses the scalar simulator
takes (:func:`control_core.simulate.simulate`), plus :class:`NonIdealities` (all off by
default, so a batch of default cases equals the scalar reference), an optional
:class:`~control_core.safety.SafetyLimits` for the supervisor, and the metric options.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
import numpy.typing as npt

from control_core.controllers import ControllerParams
from control_core.plant import EncoderParams, PlantParams
from control_core.safety import SafetyLimits
from control_core.trajectories import BaseTrajectory, FadeIn
from control_core.validation import ParameterError, require_non_negative, require_positive, require_range
from control_core.wearer import RELAXED, WearerParams

MAX_DELAY_S = 0.01
"""Longest actuator delay a case may ask for."""


@dataclass(frozen=True, slots=True)
class NonIdealities:
    """Device and wearer effects beyond the scalar model; each is off at its default.

    Attributes:
        actuator_delay_s: Transport delay of the torque command (applied
            ``round(delay / dt)`` control steps late; zero torque before the first one).
        torque_bandwidth_hz: Bandwidth of a first-order current/torque loop between
            the command and the joint (0: ideal, the command acts at once). Its state
            advances at every plant sub-step.
        velocity_noise_rad_s: Standard deviation of Gaussian noise on the velocity
            estimate (seen by the safe stop's damping; the laws differentiate the angle
            themselves, the supervisor's velocity check takes the sensed angle's change
            over :data:`~control_core.safety.SPEED_WINDOW_CHECKS` ticks).
        angle_noise_rad: Standard deviation of Gaussian noise on the sensed angle,
            before quantisation (seen by the laws and the supervisor).
        orthosis_friction_nm: Kinetic Coulomb friction of the orthosis' own joint,
            modelled stick-slip (Karnopp), on top of the plant's friction.
        orthosis_breakaway_nm: Static (breakaway) level of that friction; 0 means the
            kinetic level.
        backlash_rad: Dead band between the motor-side encoder and the joint: the
            encoder sees the joint angle through a play operator of this width.
        can_drop_probability: Probability that a tick's reply is lost.
        can_latency_s: Fixed latency of a reply.
        can_jitter_s: Scale of an exponentially distributed extra latency.
        can_reply_timeout_s: A reply later than this is late: like a lost one, the
            controller sees the previous measurement that tick (the emulator's fault
            model) and the supervisor counts the feedback as stale.
        random_bursts_per_s: Rate of random EMG bursts (Poisson), each towards
            extension or flexion with equal probability.
        random_burst_max_mv: Largest amplitude of a random burst (uniform from 0).
        random_burst_width_s: Duration of a random burst.
    """

    actuator_delay_s: float = 0.0
    torque_bandwidth_hz: float = 0.0
    velocity_noise_rad_s: float = 0.0
    angle_noise_rad: float = 0.0
    orthosis_friction_nm: float = 0.0
    orthosis_breakaway_nm: float = 0.0
    backlash_rad: float = 0.0
    can_drop_probability: float = 0.0
    can_latency_s: float = 0.0
    can_jitter_s: float = 0.0
    can_reply_timeout_s: float = 0.0008
    random_bursts_per_s: float = 0.0
    random_burst_max_mv: float = 0.03
    random_burst_width_s: float = 0.4

    def __post_init__(self) -> None:
        require_range("actuator_delay_s", self.actuator_delay_s, 0.0, MAX_DELAY_S)
        require_non_negative("torque_bandwidth_hz", self.torque_bandwidth_hz)
        require_non_negative("velocity_noise_rad_s", self.velocity_noise_rad_s)
        require_non_negative("angle_noise_rad", self.angle_noise_rad)
        require_non_negative("orthosis_friction_nm", self.orthosis_friction_nm)
        require_non_negative("orthosis_breakaway_nm", self.orthosis_breakaway_nm)
        if 0.0 < self.orthosis_breakaway_nm < self.orthosis_friction_nm:
            raise ParameterError(
                "orthosis_breakaway_nm",
                f"must not be below orthosis_friction_nm ({self.orthosis_breakaway_nm} < {self.orthosis_friction_nm})",
            )
        require_range("backlash_rad", self.backlash_rad, 0.0, 0.1)
        require_range("can_drop_probability", self.can_drop_probability, 0.0, 0.99)
        require_non_negative("can_latency_s", self.can_latency_s)
        require_non_negative("can_jitter_s", self.can_jitter_s)
        require_positive("can_reply_timeout_s", self.can_reply_timeout_s)
        require_non_negative("random_bursts_per_s", self.random_bursts_per_s)
        require_non_negative("random_burst_max_mv", self.random_burst_max_mv)
        require_positive("random_burst_width_s", self.random_burst_width_s)

    @property
    def can_faults(self) -> bool:
        """Whether replies can be lost or late."""
        late_possible = self.can_jitter_s > 0.0 or self.can_latency_s > self.can_reply_timeout_s
        return self.can_drop_probability > 0.0 or late_possible

    @property
    def breakaway_nm(self) -> float:
        """Static level of the orthosis' friction."""
        return max(self.orthosis_breakaway_nm, self.orthosis_friction_nm)


NONIDEALITY_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(NonIdealities))
"""Names of every non-ideality parameter."""

IDEAL = NonIdealities()
"""Every non-ideality off."""


@dataclass(frozen=True, eq=False)
class BatchCase:
    """One closed-loop run of a batch.

    Attributes:
        plant: Plant of eq. 1.
        controller: Law and parameters.
        trajectory: Desired angle; None when ``q_des_rad`` gives it sample by sample.
        q_des_rad: Desired angle at every control step (overrides ``trajectory``).
        wearer: Wearer torque model.
        encoder: Measurement model.
        initial_angle_rad: Starting angle; the trajectory's start when None.
        initial_velocity_rad_s: Starting velocity.
        nonideal: Device and wearer non-idealities.
        safety: Supervisor limits; None runs without a supervisor (as the scalar
            simulator does).
        noise_group: Cases with the same group draw the same random inputs (noise,
            CAN faults, random bursts): give a case's runs under different laws the
            same group to compare them on the same realisation. Default: the case's
            index in its batch.
        pair_row: Index, in the same batch, of a reference run for the deviation
            metric (e.g. the same case with the wearer relaxed), or -1.
        window_s: Interval of the window metrics (max |error| and deviation).
        reach_tolerance_rad: Band around a safety step's final angle counted as reached.
    """

    plant: PlantParams
    controller: ControllerParams
    trajectory: BaseTrajectory | FadeIn | None
    q_des_rad: npt.NDArray[np.float64] | None = None
    wearer: WearerParams = RELAXED
    encoder: EncoderParams = field(default_factory=EncoderParams)
    initial_angle_rad: float | None = None
    initial_velocity_rad_s: float = 0.0
    nonideal: NonIdealities = IDEAL
    safety: SafetyLimits | None = None
    noise_group: int | None = None
    pair_row: int = -1
    window_s: tuple[float, float] | None = None
    reach_tolerance_rad: float = 0.05

    def __post_init__(self) -> None:
        if self.trajectory is None and self.q_des_rad is None:
            raise ParameterError("trajectory", "a case needs a trajectory or an array q_des_rad")
        if self.q_des_rad is not None and not np.all(np.isfinite(self.q_des_rad)):
            raise ParameterError("q_des_rad", "must be finite")
        if self.initial_angle_rad is not None and not math.isfinite(self.initial_angle_rad):
            raise ParameterError("initial_angle_rad", f"must be finite, got {self.initial_angle_rad!r}")
        if not math.isfinite(self.initial_velocity_rad_s):
            raise ParameterError("initial_velocity_rad_s", f"must be finite, got {self.initial_velocity_rad_s!r}")
        require_positive("reach_tolerance_rad", self.reach_tolerance_rad)
        if self.window_s is not None and not self.window_s[0] <= self.window_s[1]:
            raise ParameterError("window_s", f"start must not be after end, got {self.window_s}")

    def start_angle_rad(self) -> float:
        """The angle the run starts at."""
        if self.initial_angle_rad is not None:
            return self.initial_angle_rad
        if self.q_des_rad is not None:
            return float(self.q_des_rad[0])
        assert self.trajectory is not None
        return self.trajectory.position(0.0)
