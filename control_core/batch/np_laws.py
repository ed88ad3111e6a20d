"""The four laws, the wearer and the targets over arrays of cases (numpy back end).

Each function follows its scalar counterpart operation by operation (same order of
additions and products), so the results agree with :mod:`control_core.controllers` to
rounding of the transcendental functions.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from control_core.batch.arrays import (
    TRAJ_ARRAY,
    TRAJ_HOLD,
    TRAJ_MIN_JERK,
    TRAJ_SAFETY_STEP,
    TRAJ_SINE,
    BoolArray,
    ControlArrays,
    FloatArray,
    IntArray,
    TrajArrays,
    WearerArrays,
)

TWO_PI = 2.0 * math.pi


class LawState(NamedTuple):
    """Memory of the laws: a_{k-1}, a_{k-2} (PID: integral, unused), e_{k-1}, gains."""

    a1: FloatArray
    a2: FloatArray
    e_prev: FloatArray
    gains: FloatArray


class LawOutput(NamedTuple):
    """Torque, proxy, limit bits and saturation of one step."""

    torque: FloatArray
    proxy: FloatArray
    bits: IntArray
    saturated: BoolArray


def bounded(
    value: FloatArray, rate: FloatArray, dt_s: float, lo: FloatArray, hi: FloatArray, max_step: FloatArray
) -> tuple[FloatArray, BoolArray]:
    """:func:`~control_core.controllers.gains.bounded_update` over arrays."""
    step = rate * dt_s
    held = (step > max_step) | (step < -max_step)
    step = np.minimum(np.maximum(step, -max_step), max_step)
    new = value + step
    held |= (new > hi) | (new < lo)
    return np.minimum(np.maximum(new, lo), hi), held


def adapt(
    c: ControlArrays, gains: FloatArray, e_a: FloatArray, cs: tuple[FloatArray, FloatArray, FloatArray], dt_s: float
) -> tuple[FloatArray, IntArray]:
    """Eq. 22 on the three gains of the adaptive cases; fixed-gain cases keep theirs."""
    new = gains.copy()
    bits = np.zeros(gains.shape[0], dtype=np.int64)
    lams = (c.lam_p, c.lam_i, c.lam_d)
    for j in range(3):
        g, held = bounded(gains[:, j], lams[j] * e_a * cs[j], dt_s, c.lo[:, j], c.hi[:, j], c.max_step[:, j])
        new[:, j] = np.where(c.adaptive, g, gains[:, j])
        bits |= np.where(c.adaptive & held, 2 << j, 0)
    return new, bits


def pid(
    c: ControlArrays, s: LawState, q_des: FloatArray, q_meas: FloatArray, dt_s: float
) -> tuple[LawState, LawOutput]:
    """:func:`~control_core.controllers.pid.pid_step` over arrays (``s.e_prev`` already set at step 0)."""
    e = q_des - q_meas
    integral = s.a1 + dt_s * e
    de = (e - s.e_prev) / dt_s
    kp, ki, kd = s.gains[:, 0], s.gains[:, 1], s.gains[:, 2]
    u = kp * e + ki * integral + kd * de
    limit = c.torque_limit
    saturated = (u > limit) | (u < -limit)
    u = np.minimum(np.maximum(u, -limit), limit)
    gains, bits = adapt(c, s.gains, e, (e, integral, de), dt_s)
    return LawState(integral, s.a2, e, gains), LawOutput(u, q_des, bits, saturated)


def psmc(
    c: ControlArrays, s: LawState, q_des: FloatArray, q_meas: FloatArray, dt_s: float
) -> tuple[LawState, LawOutput]:
    """:func:`~control_core.controllers.psmc.psmc_step` over arrays."""
    T = dt_s
    H = c.h
    e = q_des - q_meas
    a1, a2 = s.a1, s.a2
    kp, ki, kd = s.gains[:, 0], s.gains[:, 1], s.gains[:, 2]
    T2 = T * T
    sigma = e + H * (e - s.e_prev) / T
    c0 = (kd + kp * T + ki * T2) / T2
    c1 = (2.0 * kd + kp * T) / T2
    c2 = kd / T2
    a_star = (T2 * sigma + c.t_plus_2h * a1 - H * a2) / c.t_plus_h
    f_star = c0 * a_star - c1 * a1 + c2 * a2
    F = c.force
    saturated = (f_star > F) | (f_star < -F)
    f = np.minimum(np.maximum(f_star, -F), F)
    a = np.where(saturated, (f + c1 * a1 - c2 * a2) / c0, a_star)
    da = (a - a1) / T
    dda = (a - 2.0 * a1 + a2) / T2
    gains, bits = adapt(c, s.gains, da, (da, a, dda), T)
    return LawState(a, a1, e, gains), LawOutput(f, q_meas + da, bits, saturated)


def min_jerk_shape(tau: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`~control_core.trajectories.min_jerk_shape` over arrays."""
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    s = np.where(tau <= 0.0, 0.0, np.where(tau >= 1.0, 1.0, np.minimum(s, 1.0)))
    ds = np.where((tau <= 0.0) | (tau >= 1.0), 0.0, ds)
    return s, ds


def targets(tr: TrajArrays, k0: int, k1: int, dt_s: float) -> FloatArray:
    """q_des of steps k0..k1-1 for every case, shape (k1 - k0, N)."""
    t = (np.arange(k0, k1) * dt_s)[:, None]
    kind = tr.kind
    out = np.zeros((k1 - k0, kind.shape[0]))
    with np.errstate(invalid="ignore"):
        if np.any((kind == TRAJ_SINE) | (kind == TRAJ_SAFETY_STEP)):
            sine = tr.centre + tr.amplitude * np.sin(TWO_PI * t / tr.period)
            out = np.where(kind == TRAJ_SINE, sine, out)
            out = np.where(kind == TRAJ_SAFETY_STEP, np.where(t >= tr.switch, tr.final, sine), out)
        out = np.where(kind == TRAJ_HOLD, tr.centre, out)
        if np.any(kind == TRAJ_MIN_JERK):
            s, _ = min_jerk_shape((t - tr.mj_t0) / tr.mj_move)
            out = np.where(kind == TRAJ_MIN_JERK, tr.mj_start + (tr.mj_end - tr.mj_start) * s, out)
        explicit = kind == TRAJ_ARRAY
        if np.any(explicit):
            out[:, explicit] = tr.target[tr.row[explicit], k0:k1].T
        fading = (tr.fade > 0.0) & (t < tr.fade)
        if np.any(fading):
            s, _ = min_jerk_shape(t / np.where(tr.fade > 0.0, tr.fade, 1.0))
            out = np.where(fading, tr.fade_start + s * (out - tr.fade_start), out)
    return out


def emg(w: WearerArrays, k0: int, k1: int, dt_s: float) -> tuple[FloatArray, FloatArray]:
    """EMG envelopes of steps k0..k1-1 (the wearer's muscle, the opposite one), (k1 - k0, N) each."""
    t = (np.arange(k0, k1) * dt_s)[:, None]
    main = np.zeros((k1 - k0, w.baseline.shape[0]))
    opposite = np.zeros_like(main)
    for j in range(w.amp.shape[1]):
        if not np.any(w.amp[:, j] > 0.0):
            continue
        x = (t - w.centre[:, j]) / w.width[:, j]
        env = np.where(np.abs(x) >= 0.5, 0.0, w.amp[:, j] * 0.5 * (1.0 + np.cos(TWO_PI * x)))
        main += np.where(w.sign[:, j] > 0.0, env, 0.0)
        opposite += np.where(w.sign[:, j] < 0.0, env, 0.0)
    return w.baseline + main, opposite


def activation(w: WearerArrays, a: FloatArray, emg_mv: FloatArray) -> FloatArray:
    """:func:`~control_core.wearer.wearer_step`'s activation update over arrays."""
    u = np.minimum(np.maximum(emg_mv / w.emg_max, 0.0), 1.0)
    factor = np.where(u > a, w.f_act, w.f_deact)
    return u + (a - u) * factor
