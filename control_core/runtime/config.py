"""What a session runs: the run configuration the planner builds and the runner takes.

A session is one of two kinds of exercise:

- **tracking**: a trajectory (faded in from the measured angle) tracked by a control
  law: ``controller`` and ``trajectory`` are set;
- **pendulum test**: the protocol of :mod:`control_core.pendulum` (lift, hold,
  release, return per trial): ``pendulum`` is set, and neither of the other two.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from control_core.contract import PERIOD_S
from control_core.controllers import ControllerParams
from control_core.pendulum.protocol import PendulumProtocol
from control_core.plant import PlantParams
from control_core.reflex import ReflexParams
from control_core.safety import SafetyLimits
from control_core.trajectories import BaseTrajectory
from control_core.validation import ParameterError, require_positive
from control_core.wearer import WearerParams
from control_core.wind_down import WindDownParams

PENDULUM_KIND = "pendulum"
"""The ``kind`` of a pendulum-test session (a tracking session's is its trajectory's)."""


@dataclass(frozen=True)
class PendulumRun:
    """A pendulum test as the loop runs it.

    Attributes:
        protocol: Phases, speeds, thresholds and trials.
        model: The current model of the leg: its static torque
            (``tau_g cos q + K (q - q_r)``) is fed forward during the lift, the hold
            and the return.
        torque_limit_nm: Largest torque written (the smaller of the subject's and the
            actuator's limits).
    """

    protocol: PendulumProtocol
    model: PlantParams
    torque_limit_nm: float

    def __post_init__(self) -> None:
        require_positive("torque_limit_nm", self.torque_limit_nm)


@dataclass(frozen=True)
class RunConfig:
    """What a session runs.

    Attributes:
        controller: Control law and parameters (tracking sessions).
        trajectory: Desired angle (tracking sessions; the runner fades into it from the
            measured angle).
        safety: Supervisor limits.
        period_s: Loop period (1 kHz by default).
        fade_in_s: Duration of the blend from the start angle into the trajectory.
        authority_fade_s: Duration of the blend of the law's torque from 0 to 1 at start
            (also how fast an ending that begins below full authority takes it back).
        wind_down: How a completed or stopped exercise ends (the resting posture and
            the move, hold and release); None: rest where the leg started.
        wearer: Simulated wearer torque (simulated legs only; None: relaxed / real).
        realtime_priority: Ask the OS for SCHED_FIFO for the loop thread.
        pendulum: The pendulum test (pendulum sessions; then no controller and no
            trajectory).
        reflex: The simulated wearer's stretch reflex (simulated legs only; None: no
            reflex). It acts on the measured velocity, added to the wearer torque.
    """

    controller: ControllerParams | None = None
    trajectory: BaseTrajectory | None = None
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    period_s: float = PERIOD_S
    fade_in_s: float = 1.0
    authority_fade_s: float = 0.25
    wind_down: WindDownParams | None = None
    wearer: WearerParams | None = None
    realtime_priority: bool = True
    pendulum: PendulumRun | None = None
    reflex: ReflexParams | None = None

    def __post_init__(self) -> None:
        if self.pendulum is None and (self.controller is None or self.trajectory is None):
            raise ParameterError("controller", "a tracking session needs a controller and a trajectory")
        if self.pendulum is not None and (self.controller is not None or self.trajectory is not None):
            raise ParameterError("pendulum", "a pendulum test has no controller or trajectory of its own")

    @property
    def kind(self) -> str:
        """``pendulum`` for a pendulum test, else the trajectory's kind."""
        if self.pendulum is not None:
            return PENDULUM_KIND
        assert self.trajectory is not None
        return self.trajectory.kind

    @property
    def torque_limit_nm(self) -> float:
        """The largest torque the session's law may command."""
        if self.pendulum is not None:
            return self.pendulum.torque_limit_nm
        assert self.controller is not None
        return self.controller.torque_limit_nm
