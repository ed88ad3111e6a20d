"""Scalar building blocks of the compiled kernel (numba ``njit``), one case at a time.

Each function is the scalar step function it names, written over the packed arrays'
entries of case ``i``, with the same operations in the same order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from control_core.batch.arrays import (
    TRAJ_ARRAY,
    TRAJ_HOLD,
    TRAJ_MIN_JERK,
    TRAJ_SAFETY_STEP,
    ControlArrays,
    FloatArray,
    PlantArrays,
    SafetyArrays,
    TrajArrays,
    WearerArrays,
)
from control_core.batch.codes import (
    REASON_NON_FINITE_CONTROL,
    REASON_NON_FINITE_FEEDBACK,
    REASON_RANGE_OF_MOTION,
    REASON_STALE_FEEDBACK,
    REASON_TRACKING_ERROR,
    REASON_VELOCITY,
)
from control_core.safety import SPEED_WINDOW_S

TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def min_jerk_shape(tau: float) -> float:
    """s(tau) of :func:`~control_core.trajectories.min_jerk_shape`."""
    if tau <= 0.0:
        return 0.0
    if tau >= 1.0:
        return 1.0
    t2 = tau * tau
    return min(1.0, t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2))


@njit(cache=True, inline="always")
def target(tr: TrajArrays, i: int, k: int, t: float) -> float:
    """q_des of case ``i`` at tick ``k`` (time ``t``)."""
    kind = tr.kind[i]
    if kind == TRAJ_ARRAY:
        return float(tr.target[tr.row[i], k])
    if kind == TRAJ_HOLD:
        q = tr.centre[i]
    elif kind == TRAJ_MIN_JERK:
        s = min_jerk_shape((t - tr.mj_t0[i]) / tr.mj_move[i])
        q = tr.mj_start[i] + (tr.mj_end[i] - tr.mj_start[i]) * s
    elif kind == TRAJ_SAFETY_STEP and t >= tr.switch[i]:
        q = tr.final[i]
    else:
        q = tr.centre[i] + tr.amplitude[i] * math.sin(TWO_PI * t / tr.period[i])
    fade = tr.fade[i]
    if fade > 0.0 and t < fade:
        s = min_jerk_shape(t / fade)
        q = tr.fade_start[i] + s * (q - tr.fade_start[i])
    return float(q)


@njit(cache=True, inline="always")
def emg(w: WearerArrays, i: int, t: float) -> tuple[float, float]:
    """EMG envelope of the wearer's muscle and of the opposite one at ``t``."""
    main = 0.0
    opposite = 0.0
    for j in range(w.amp.shape[1]):
        amp = w.amp[i, j]
        if amp == 0.0:
            continue
        x = (t - w.centre[i, j]) / w.width[i, j]
        if abs(x) >= 0.5:
            continue
        env = amp * 0.5 * (1.0 + math.cos(TWO_PI * x))
        if w.sign[i, j] > 0.0:
            main += env
        else:
            opposite += env
    return w.baseline[i] + main, opposite


@njit(cache=True, inline="always")
def activation(w: WearerArrays, i: int, a: float, emg_mv: float) -> float:
    """Activation update of :func:`~control_core.wearer.wearer_step`."""
    u = min(max(emg_mv / w.emg_max[i], 0.0), 1.0)
    factor = w.f_act[i] if u > a else w.f_deact[i]
    return float(u + (a - u) * factor)


@njit(cache=True, inline="always")
def bounded(value: float, rate: float, dt_s: float, lo: float, hi: float, max_step: float) -> tuple[float, bool]:
    """:func:`~control_core.controllers.gains.bounded_update`."""
    step = rate * dt_s
    held = False
    if step > max_step:
        step = max_step
        held = True
    elif step < -max_step:
        step = -max_step
        held = True
    new = value + step
    if new > hi:
        new = hi
        held = True
    elif new < lo:
        new = lo
        held = True
    return new, held


@njit(cache=True, inline="always")
def adapt(c: ControlArrays, i: int, g: np.ndarray, e_a: float, c_p: float, c_i: float, c_d: float, dt_s: float) -> int:
    """Eq. 22 on the gains ``g`` (updated in place); returns the limit bits."""
    bits = 0
    rates = (c.lam_p[i] * e_a * c_p, c.lam_i[i] * e_a * c_i, c.lam_d[i] * e_a * c_d)
    for j in range(3):
        g[j], held = bounded(g[j], rates[j], dt_s, c.lo[i, j], c.hi[i, j], c.max_step[i, j])
        if held:
            bits |= 2 << j
    return bits


@njit(cache=True, inline="always")
def law(
    c: ControlArrays, i: int, mem: np.ndarray, g: np.ndarray, e: float, q_meas: float, q_des: float, dt_s: float
) -> tuple[float, float, int, bool]:
    """PID/APID or PSMC/APSMC; ``mem`` = [a1, a2, e_prev] and ``g`` updated in place.

    Returns:
        Torque, proxy position, limit bits, saturation.
    """
    T = dt_s
    a1, a2, e_prev = mem[0], mem[1], mem[2]
    kp, ki, kd = g[0], g[1], g[2]
    bits = 0
    if not c.proxy[i]:
        integral = a1 + T * e
        de = (e - e_prev) / T
        u = kp * e + ki * integral + kd * de
        limit = c.torque_limit[i]
        saturated = u > limit or u < -limit
        u = min(max(u, -limit), limit)
        if c.adaptive[i]:
            bits = adapt(c, i, g, e, e, integral, de, T)
        mem[0], mem[2] = integral, e
        return u, q_des, bits, saturated
    H = c.h[i]
    T2 = T * T
    sigma = e + H * (e - e_prev) / T
    c0 = (kd + kp * T + ki * T2) / T2
    c1 = (2.0 * kd + kp * T) / T2
    c2 = kd / T2
    a_star = (T2 * sigma + c.t_plus_2h[i] * a1 - H * a2) / c.t_plus_h[i]
    f_star = c0 * a_star - c1 * a1 + c2 * a2
    F = c.force[i]
    saturated = True
    if f_star > F:
        f = F
        a = (f + c1 * a1 - c2 * a2) / c0
    elif f_star < -F:
        f = -F
        a = (f + c1 * a1 - c2 * a2) / c0
    else:
        f = f_star
        a = a_star
        saturated = False
    da = (a - a1) / T
    if c.adaptive[i]:
        dda = (a - 2.0 * a1 + a2) / T2
        bits = adapt(c, i, g, da, da, a, dda, T)
    mem[0], mem[1], mem[2] = a, a1, e
    return f, q_meas + da, bits, saturated


@njit(cache=True, inline="always")
def plant_substep(p: PlantArrays, i: int, q: float, qd: float, drive: float, karnopp: bool) -> tuple[float, float]:
    """One sub-step of :func:`~control_core.plant.plant_step` (tanh or stick-slip)."""
    h = p.h[i]
    if not karnopp:
        qd = qd + p.hinvj[i] * (
            drive
            - p.tau_g[i] * math.cos(q)
            - p.coulomb[i] * math.tanh(qd * p.inv_eps[i])
            - p.viscous[i] * qd
            - p.stiffness[i] * (q - p.rest[i])
        )
        return q + h * qd, qd
    own = p.coulomb[i] if p.stick[i] else 0.0
    kin = own + p.dev_friction[i]
    brk = own + p.dev_breakaway[i]
    applied = drive - p.tau_g[i] * math.cos(q) - p.stiffness[i] * (q - p.rest[i])
    if abs(qd) < p.v_stick[i] and abs(applied) <= brk:
        qd = 0.0
    else:
        direction = qd if qd != 0.0 else applied
        friction = kin if direction > 0 else -kin
        smooth = 0.0 if p.stick[i] else p.coulomb[i] * math.tanh(qd * p.inv_eps[i])
        qd_new = qd + p.hinvj[i] * (applied - smooth - friction - p.viscous[i] * qd)
        if qd != 0.0 and qd * qd_new < 0.0 and abs(applied) <= kin:
            qd_new = 0.0
        qd = qd_new
    return q + h * qd, qd


@njit(cache=True, inline="always")
def check(
    s: SafetyArrays,
    i: int,
    now: float,
    last_fresh: float,
    q: float,
    v: float,
    speed: float,
    fresh: bool,
    q_des: float,
    tau: float,
    gains_sum: float,
) -> int:
    """:meth:`~control_core.safety.SafetySupervisor.check`: the first failing reason, 0 if none
    (``speed``: the windowed speed, :func:`windowed_speed`)."""
    if not fresh and not math.isnan(last_fresh) and now - last_fresh > s.feedback_timeout[i]:
        return REASON_STALE_FEEDBACK
    if not (math.isfinite(q) and math.isfinite(v)):
        return REASON_NON_FINITE_FEEDBACK
    if not (math.isfinite(q_des) and math.isfinite(tau) and math.isfinite(gains_sum)):
        return REASON_NON_FINITE_CONTROL
    if q < s.rom_lo[i] or q > s.rom_hi[i]:
        return REASON_RANGE_OF_MOTION
    if abs(speed) > s.velocity[i]:
        return REASON_VELOCITY
    if abs(q_des - q) > s.tracking[i]:
        return REASON_TRACKING_ERROR
    return 0


@njit(cache=True, inline="always")
def windowed_speed(ring: FloatArray, checks: int, t: float, q: float) -> float:
    """:func:`~control_core.safety.windowed_speed_rad_s` over the last checks, kept in ``ring``
    (``(time, angle)`` rows, :data:`~control_core.safety.SPEED_WINDOW_CHECKS` of them; ``checks``
    made so far); records this check in it."""
    n = ring.shape[0]
    if checks == 0:
        old_t, old_q = t, q
    else:
        j = 0 if checks < n else checks % n
        old_t, old_q = ring[j, 0], ring[j, 1]
    ring[checks % n, 0] = t
    ring[checks % n, 1] = q
    return (q - old_q) / max(t - old_t, SPEED_WINDOW_S)


@njit(cache=True, inline="always")
def safe_stop(s: SafetyArrays, i: int, elapsed: float, v: float, tau_trip: float) -> float:
    """:meth:`~control_core.safety.SafetySupervisor.safe_stop_torque` at ``elapsed`` after the trip."""
    damp = 0.0
    if math.isfinite(v):
        damp = -s.damping[i] * v
        cap = s.damping_cap[i]
        damp = cap if damp > cap else (-cap if damp < -cap else damp)
    ramp, hold = s.ramp[i], s.hold[i]
    if elapsed < ramp:
        r = elapsed / ramp
        return float((1.0 - r) * tau_trip + r * damp)
    if elapsed < ramp + hold:
        return damp
    if elapsed < 2 * ramp + hold:
        r = (elapsed - ramp - hold) / ramp
        return float((1.0 - r) * damp)
    return 0.0
