"""Plant, sensor, actuator and supervisor over arrays of cases (numpy back end)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from control_core.batch.arrays import BoolArray, FloatArray, IntArray, PlantArrays, SafetyArrays
from control_core.batch.codes import (
    REASON_NON_FINITE_CONTROL,
    REASON_NON_FINITE_FEEDBACK,
    REASON_RANGE_OF_MOTION,
    REASON_STALE_FEEDBACK,
    REASON_TRACKING_ERROR,
    REASON_VELOCITY,
)
from control_core.safety import SPEED_WINDOW_CHECKS, SPEED_WINDOW_S


def plant_substeps(
    p: PlantArrays,
    q: FloatArray,
    qd: FloatArray,
    drives: list[FloatArray],
    karnopp: BoolArray,
    any_tanh: bool,
    any_karnopp: bool,
) -> tuple[FloatArray, FloatArray]:
    """:func:`~control_core.plant.plant_step` over arrays, with the drive of each sub-step.

    Cases in ``karnopp`` use the stick-slip model (the plant's, the orthosis' or both),
    the others the tanh model.
    """
    kin = np.where(p.stick, p.coulomb, 0.0) + p.dev_friction
    brk = np.where(p.stick, p.coulomb, 0.0) + p.dev_breakaway
    smooth_c = np.where(p.stick, 0.0, p.coulomb)
    qd_tanh = qd
    for d in drives:
        cos_q = np.cos(q)
        if any_tanh:
            acc = (
                d - p.tau_g * cos_q - p.coulomb * np.tanh(qd * p.inv_eps) - p.viscous * qd - p.stiffness * (q - p.rest)
            )
            qd_tanh = qd + p.hinvj * acc
        if any_karnopp:
            applied = d - p.tau_g * cos_q - p.stiffness * (q - p.rest)
            stuck = (np.abs(qd) < p.v_stick) & (np.abs(applied) <= brk)
            direction = np.where(qd != 0.0, qd, applied)
            friction = np.where(direction > 0, kin, -kin)
            smooth = smooth_c * np.tanh(qd * p.inv_eps)
            qd_new = qd + p.hinvj * (applied - smooth - friction - p.viscous * qd)
            reverse = (qd != 0.0) & (qd * qd_new < 0.0) & (np.abs(applied) <= kin)
            qd_k = np.where(stuck | reverse, 0.0, qd_new)
            qd = np.where(karnopp, qd_k, qd_tanh) if any_tanh else qd_k
        else:
            qd = qd_tanh
        q = q + p.h * qd
    return q, qd


def lagged_drives(
    tau_act: FloatArray, command: FloatArray, lag_alpha: FloatArray, tau_h: FloatArray, substeps: int
) -> tuple[FloatArray, list[FloatArray]]:
    """First-order torque loop stepped per sub-step; returns its state and each sub-step's drive."""
    on = lag_alpha > 0.0
    drives = []
    for _ in range(substeps):
        tau_act = np.where(on, tau_act + lag_alpha * (command - tau_act), command)
        drives.append(tau_act + tau_h)
    return tau_act, drives


class Supervision(NamedTuple):
    """Supervisor memory: trip flags and times, torque at the trip, last fresh feedback, reason,
    and the last checks' times and angles (``(SPEED_WINDOW_CHECKS, n)`` rings, ``checks`` made)."""

    tripped: BoolArray
    trip_t: FloatArray
    tau_trip: FloatArray
    last_fresh: FloatArray
    reason: IntArray
    ring_t: FloatArray
    ring_q: FloatArray
    checks: int

    @staticmethod
    def start(n: int) -> Supervision:
        """Nothing checked yet, for ``n`` cases."""
        return Supervision(
            np.zeros(n, np.bool_),
            np.full(n, np.nan),
            np.zeros(n),
            np.full(n, np.nan),
            np.zeros(n, np.int64),
            np.zeros((SPEED_WINDOW_CHECKS, n)),
            np.zeros((SPEED_WINDOW_CHECKS, n)),
            0,
        )


def windowed_speed(sup: Supervision, now_s: float, q: FloatArray) -> FloatArray:
    """:func:`~control_core.safety.windowed_speed_rad_s` over the last checks (the rings); records
    this check in them (every case is checked at every tick: a tripped one is not read again)."""
    n, c = sup.ring_t.shape[0], sup.checks
    if c == 0:
        old_t, old_q = np.full_like(q, now_s), q
    else:
        j = 0 if c < n else c % n
        old_t, old_q = sup.ring_t[j].copy(), sup.ring_q[j].copy()
    sup.ring_t[c % n] = now_s
    sup.ring_q[c % n] = q
    with np.errstate(invalid="ignore"):
        return (q - old_q) / np.maximum(now_s - old_t, SPEED_WINDOW_S)


def supervise(
    s: SafetyArrays,
    sup: Supervision,
    now_s: float,
    q: FloatArray,
    v: FloatArray,
    fresh: BoolArray,
    q_des: FloatArray,
    tau: FloatArray,
    gains_sum: FloatArray,
    last_tau: FloatArray,
) -> Supervision:
    """:meth:`~control_core.safety.SafetySupervisor.check` and ``trip`` over arrays."""
    armed = s.enabled & ~sup.tripped
    speed = windowed_speed(sup, now_s, q)
    sup = sup._replace(checks=sup.checks + 1)
    last_fresh = np.where(fresh | np.isnan(sup.last_fresh), now_s, sup.last_fresh)
    with np.errstate(invalid="ignore"):
        conditions = [
            ~fresh & ~np.isnan(sup.last_fresh) & (now_s - sup.last_fresh > s.feedback_timeout),
            ~(np.isfinite(q) & np.isfinite(v)),
            ~(np.isfinite(q_des) & np.isfinite(tau) & np.isfinite(gains_sum)),
            (q < s.rom_lo) | (q > s.rom_hi),
            np.abs(speed) > s.velocity,
            np.abs(q_des - q) > s.tracking,
        ]
    codes = [
        REASON_STALE_FEEDBACK,
        REASON_NON_FINITE_FEEDBACK,
        REASON_NON_FINITE_CONTROL,
        REASON_RANGE_OF_MOTION,
        REASON_VELOCITY,
        REASON_TRACKING_ERROR,
    ]
    reason = np.select(conditions, codes, 0)
    new = armed & (reason > 0)
    if not np.any(new):
        return sup._replace(last_fresh=last_fresh)
    return sup._replace(
        tripped=sup.tripped | new,
        trip_t=np.where(new, now_s, sup.trip_t),
        tau_trip=np.where(new, np.where(np.isfinite(last_tau), last_tau, 0.0), sup.tau_trip),
        last_fresh=last_fresh,
        reason=np.where(new, reason, sup.reason),
    )


def safe_stop(s: SafetyArrays, sup: Supervision, now_s: float, v: FloatArray) -> FloatArray:
    """:meth:`~control_core.safety.SafetySupervisor.safe_stop_torque` over arrays (NaN-free)."""
    elapsed = now_s - sup.trip_t
    with np.errstate(invalid="ignore"):
        damp = np.minimum(np.maximum(-s.damping * v, -s.damping_cap), s.damping_cap)
    damp = np.where(np.isfinite(v), damp, 0.0)
    ramp, hold = s.ramp, s.hold
    r1 = elapsed / ramp
    r3 = (elapsed - ramp - hold) / ramp
    return np.select(
        [elapsed < ramp, elapsed < ramp + hold, elapsed < 2 * ramp + hold],
        [(1.0 - r1) * sup.tau_trip + r1 * damp, damp, (1.0 - r3) * damp],
        0.0,
    )
