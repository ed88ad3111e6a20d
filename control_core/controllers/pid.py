"""PID and adaptive PID (APID) in discrete time.

With e = q_d - q, the integral by rectangles and the derivative by backward difference:

    I_k = I_{k-1} + T e_k,   e'_k = (e_k - e_{k-1}) / T
    tau_k = clamp(Kp e_k + Ki I_k + Kd e'_k, -tau_max, tau_max)

APID adapts the gains by the paper's eq. 22 applied to the PID error (the
"adaptive interaction" rule): Kp' = lambda e e, Ki' = lambda e I, Kd' = lambda e e',
integrated once per step after the output is computed, within the gain limits
(:func:`~control_core.controllers.adaptation.adapt_gains`). The new gains act from the
next step on. There is no anti-windup: the paper's PID has none.
"""

from __future__ import annotations

from control_core.controllers.adaptation import adapt_gains
from control_core.controllers.types import ControllerOutput, ControllerParams, ControllerState


def pid_step(
    params: ControllerParams, state: ControllerState, q_des_rad: float, q_meas_rad: float, dt_s: float
) -> tuple[ControllerState, ControllerOutput]:
    """One step of PID (fixed gains) or APID (``params.kind == "apid"``).

    Args:
        params: Law parameters.
        state: Memory from the previous step (or :func:`initial_state`).
        q_des_rad: Desired angle at this step.
        q_meas_rad: Measured angle at this step.
        dt_s: Sample time T.

    Returns:
        The new state and the step's output.
    """
    e = q_des_rad - q_meas_rad
    e_prev = state.e_prev if state.started else e
    integral = state.a1 + dt_s * e
    de = (e - e_prev) / dt_s
    kp, ki, kd = state.kp, state.ki, state.kd
    u = kp * e + ki * integral + kd * de
    limit = params.torque_limit_nm
    saturated = False
    if u > limit:
        u = limit
        saturated = True
    elif u < -limit:
        u = -limit
        saturated = True
    bits = 0
    if params.kind == "apid":
        kp, ki, kd, bits = adapt_gains(params, kp, ki, kd, e, e, integral, de, dt_s)
    return (
        ControllerState(integral, 0.0, e, kp, ki, kd, True),
        ControllerOutput(u, q_des_rad, kp, ki, kd, bits, saturated),
    )
