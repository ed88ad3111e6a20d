"""Proxy-based sliding mode control (PSMC) and its adaptive form (APSMC), discrete time.

Kikuuwe et al. 2010; paper eqs. 9-16 and 23. State a_{k-1}, a_{k-2}, where a is the
integral of proxy minus measured position. Sample time T, backward differences,
e = q_d - q:

    sigma_k = e_k + H (e_k - e_{k-1}) / T                          (eq. 10)
    c0 = (Kd + Kp T + Ki T^2) / T^2,  c1 = (2 Kd + Kp T) / T^2,  c2 = Kd / T^2
    a*  = (T^2 sigma_k + (T + 2H) a_{k-1} - H a_{k-2}) / (T + H)   (proxy on the surface)
    f*  = c0 a* - c1 a_{k-1} + c2 a_{k-2}
    f_k = clamp(f*, -F, F)
    a_k = a*                                    if |f*| <= F
    a_k = (f_k + c1 a_{k-1} - c2 a_{k-2}) / c0   otherwise

This solves ``f = Kp a' + Ki a + Kd a'' = F sgn(sigma - a' - H a'')`` exactly at each
step (eq. 16 in the limit T -> 0). With F very large it is PID with the same gains.
The bound used is min(F, torque limit), so the torque written never exceeds the actuator
limit and the proxy stays consistent with the torque actually commanded.

APSMC integrates eq. 23 once per step after the output, with a' = (a_k - a_{k-1})/T
and a'' = (a_k - 2 a_{k-1} + a_{k-2}) / T^2:

    Kp' = lambda_p a' a',   Ki' = lambda_i a' a,   Kd' = lambda_d a' a''

The paper's third line of eq. 23 reads K_p: a typo, it is K_d. Each gain stays within
its limits (:func:`~control_core.controllers.gains.bounded_update`).

Initial state: on the first step the proxy starts at the measured position (a' = 0,
a = 0), so a session that starts with an error recovers along the sliding surface,
like after a jump in the target. The previous error is taken equal to the first error
(no derivative kick in sigma).
"""

from __future__ import annotations

from control_core.controllers.adaptation import adapt_gains
from control_core.controllers.types import ControllerOutput, ControllerParams, ControllerState


def psmc_step(
    params: ControllerParams, state: ControllerState, q_des_rad: float, q_meas_rad: float, dt_s: float
) -> tuple[ControllerState, ControllerOutput]:
    """One step of PSMC (fixed gains) or APSMC (``params.kind == "apsmc"``).

    Args:
        params: Law parameters (H in ``h_s``, F in ``force_limit_nm``).
        state: Memory from the previous step (or :func:`initial_state`).
        q_des_rad: Desired angle at this step.
        q_meas_rad: Measured angle at this step.
        dt_s: Sample time T.

    Returns:
        The new state and the step's output; ``proxy_rad`` is p = q + a'.
    """
    T = dt_s
    H = params.h_s
    e = q_des_rad - q_meas_rad
    if state.started:
        e_prev = state.e_prev
        a1 = state.a1
        a2 = state.a2
    else:
        e_prev = e
        a1 = 0.0
        a2 = 0.0
    kp, ki, kd = state.kp, state.ki, state.kd
    T2 = T * T
    sigma = e + H * (e - e_prev) / T
    c0 = (kd + kp * T + ki * T2) / T2
    c1 = (2.0 * kd + kp * T) / T2
    c2 = kd / T2
    a_star = (T2 * sigma + (T + 2.0 * H) * a1 - H * a2) / (T + H)
    f_star = c0 * a_star - c1 * a1 + c2 * a2
    # The proxy's force bound cannot exceed what the actuator may deliver.
    F = min(params.force_limit_nm, params.torque_limit_nm)
    saturated = False
    if f_star > F:
        f = F
        a = (f + c1 * a1 - c2 * a2) / c0
        saturated = True
    elif f_star < -F:
        f = -F
        a = (f + c1 * a1 - c2 * a2) / c0
        saturated = True
    else:
        f = f_star
        a = a_star
    da = (a - a1) / T
    bits = 0
    if params.kind == "apsmc":
        dda = (a - 2.0 * a1 + a2) / T2
        kp, ki, kd, bits = adapt_gains(params, kp, ki, kd, da, da, a, dda, T)
    return (
        ControllerState(a, a1, e, kp, ki, kd, True),
        ControllerOutput(f, q_meas_rad + da, kp, ki, kd, bits, saturated),
    )
