"""The four control laws of the paper: PID, APID, PSMC and APSMC.

Each law is a pure step function ``step(params, state, q_des_rad, q_meas_rad, dt_s)``
returning ``(new_state, output)``; :func:`controller_step` dispatches on
``params.kind``. :class:`Controller` wraps a law and its state for a loop that prefers
an object.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from control_core.controllers.gains import UNLIMITED, GainLimits, Gains, bounded_update
from control_core.controllers.pid import pid_step
from control_core.controllers.presets import (
    CONTROLLER_PRESETS,
    ControllerPreset,
    controller_preset,
)
from control_core.controllers.psmc import psmc_step
from control_core.controllers.types import (
    ADAPTIVE_KINDS,
    CONTROLLER_KINDS,
    PROXY_KINDS,
    AdaptationRates,
    ControllerKind,
    ControllerOutput,
    ControllerParams,
    ControllerState,
    initial_state,
)

StepFunction = Callable[
    [ControllerParams, ControllerState, float, float, float], tuple[ControllerState, ControllerOutput]
]

STEP_FUNCTIONS: dict[str, StepFunction] = {
    "pid": pid_step,
    "apid": pid_step,
    "psmc": psmc_step,
    "apsmc": psmc_step,
}


def step_function(kind: str) -> StepFunction:
    """The pure step function of controller ``kind``."""
    return STEP_FUNCTIONS[kind]


def controller_step(
    params: ControllerParams, state: ControllerState, q_des_rad: float, q_meas_rad: float, dt_s: float
) -> tuple[ControllerState, ControllerOutput]:
    """One step of the law named by ``params.kind``."""
    return STEP_FUNCTIONS[params.kind](params, state, q_des_rad, q_meas_rad, dt_s)


class Controller:
    """A control law with its state, for loops that hold one object.

    Not thread-safe: one loop steps it.
    """

    def __init__(self, params: ControllerParams) -> None:
        self.params = params
        self.state = initial_state(params)
        self._step = STEP_FUNCTIONS[params.kind]

    def step(self, q_des_rad: float, q_meas_rad: float, dt_s: float) -> ControllerOutput:
        """Advance the law by one sample and return its output."""
        self.state, out = self._step(self.params, self.state, q_des_rad, q_meas_rad, dt_s)
        return out

    def set_gain_limits(self, limits: GainLimits) -> None:
        """Replace the gain limits; the current gains are brought inside them at once."""
        s = self.state
        self.state = s._replace(
            kp=min(max(s.kp, limits.kp_min), limits.kp_max),
            ki=min(max(s.ki, limits.ki_min), limits.ki_max),
            kd=min(max(s.kd, limits.kd_min), limits.kd_max),
        )
        p = self.params
        self.params = replace(
            p,
            gain_limits=limits,
            kp=min(max(p.kp, limits.kp_min), limits.kp_max),
            ki=min(max(p.ki, limits.ki_min), limits.ki_max),
            kd=min(max(p.kd, limits.kd_min), limits.kd_max),
        )


__all__ = [
    "ADAPTIVE_KINDS",
    "CONTROLLER_KINDS",
    "CONTROLLER_PRESETS",
    "PROXY_KINDS",
    "UNLIMITED",
    "AdaptationRates",
    "Controller",
    "ControllerKind",
    "ControllerOutput",
    "ControllerParams",
    "ControllerPreset",
    "ControllerState",
    "GainLimits",
    "Gains",
    "bounded_update",
    "controller_preset",
    "controller_step",
    "initial_state",
    "pid_step",
    "psmc_step",
    "step_function",
]
