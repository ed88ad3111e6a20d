"""What a session runs: the run configuration the planner builds and the runner takes."""

from __future__ import annotations

from dataclasses import dataclass, field

from control_core.controllers import ControllerParams
from control_core.safety import SafetyLimits
from control_core.trajectories import BaseTrajectory
from control_core.wearer import WearerParams
from control_core.wind_down import WindDownParams


@dataclass(frozen=True)
class RunConfig:
    """What a session runs.

    Attributes:
        controller: Control law and parameters.
        trajectory: Desired angle (the runner fades into it from the measured angle).
        safety: Supervisor limits.
        period_s: Loop period (1 kHz by default).
        fade_in_s: Duration of the blend from the start angle into the trajectory.
        authority_fade_s: Duration of the blend of the law's torque from 0 to 1 at start.
        wind_down: How a completed or stopped exercise ends (the resting posture and
            the move, hold and release); None: rest where the leg started.
        wearer: Simulated wearer torque (simulated legs only; None: relaxed / real).
        realtime_priority: Ask the OS for SCHED_FIFO for the loop thread.
    """

    controller: ControllerParams
    trajectory: BaseTrajectory
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    period_s: float = 0.001
    fade_in_s: float = 1.0
    authority_fade_s: float = 0.25
    wind_down: WindDownParams | None = None
    wearer: WearerParams | None = None
    realtime_priority: bool = True
