"""The compiled back end (numba): one tight loop per case, cases spread over the cores.

Same tick as :mod:`control_core.batch.np_kernel`. Cases whose deviation metric refers to
another case (``pair_row``) run in a second pass, after the cases they refer to have
left their error series behind.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from control_core.batch import nb_parts as parts
from control_core.batch.arrays import (
    ControlArrays,
    FloatArray,
    IntArray,
    MetricArrays,
    Packed,
    PlantArrays,
    SafetyArrays,
    SensorArrays,
    TrajArrays,
    WearerArrays,
)
from control_core.batch.result import RAW_SERIES, Accumulators
from control_core.safety import SPEED_WINDOW_CHECKS

N_SERIES = len(RAW_SERIES)


@njit(cache=True, inline="always")
def _sense(sn: SensorArrays, i: int, k: int, q: float, st: np.ndarray, dt_s: float, can: bool) -> bool:
    """Backlash, noise, quantisation, differentiation, CAN faults; ``st`` = sensor state, in place.

    ``st`` = [m_angle, m_vel, seen_q, seen_v, age, play]. Returns whether the tick is fresh.
    """
    bh = sn.backlash_half[i]
    play = min(max(st[5], q - bh), q + bh)
    st[5] = play
    x = play
    if sn.ang_normal.shape[1] > 1:
        x = x + sn.ang_noise[i] * sn.ang_normal[sn.group[i], k]
    res = sn.res[i]
    qm = x
    if res > 0.0 and math.isfinite(x):
        qm = np.floor(x / res + 0.5) * res
    raw = (qm - st[0]) / (dt_s * st[4]) if can else (qm - st[0]) / dt_s
    alpha = sn.alpha[i]
    vel = st[1] + alpha * (raw - st[1]) if alpha > 0.0 else raw
    seen_v = vel
    if sn.vel_normal.shape[1] > 1:
        seen_v = vel + sn.vel_noise[i] * sn.vel_normal[sn.group[i], k]
    if can and sn.stale[sn.group[i], k]:
        st[4] += 1.0
        return False
    st[0], st[1], st[2], st[3], st[4] = qm, vel, qm, seen_v, 1.0
    return True


@njit(cache=True, inline="always")
def _actuate(
    sn: SensorArrays, i: int, k: int, sent: float, buf: np.ndarray, lag: np.ndarray, tau_h: float, drives: np.ndarray
) -> None:
    """Delay and torque loop: fills ``drives`` (one per sub-step) from the torque sent."""
    cmd = sent
    d = sn.delay_steps[i]
    if buf.shape[0] > 1:
        size = buf.shape[0]
        buf[k % size] = sent
        cmd = buf[(k - d) % size] if k >= d else 0.0
    alpha = sn.lag_alpha[i]
    if alpha <= 0.0:
        lag[0] = cmd
    for j in range(drives.shape[0]):
        if alpha > 0.0:
            lag[0] = lag[0] + alpha * (cmd - lag[0])
        drives[j] = lag[0] + tau_h


F_SUM_E2, F_MAX_E, F_MAX_TAU, F_DIRECTION, F_OVERSHOOT, F_PEAK, F_WIN_E, F_WIN_DEV, F_MAX_TAU_H, F_TRIP_T = range(10)
F_GAINS = 10
N_FLOAT = 13
I_TICKS, I_SAT, I_HITS = 0, 1, 2
I_FIRST_AFTER, I_LAST_OUT, I_OUT_LAST, I_STALE, I_TRIPPED, I_REASON, I_DIVERGED = range(5, 12)
N_INT = 12
"""Columns of the kernel's float and integer accumulator rows."""


@njit(cache=True, inline="always")
def _metrics(
    m: MetricArrays,
    fa: FloatArray,
    ia: IntArray,
    i: int,
    k: int,
    t: float,
    e: float,
    q: float,
    v: float,
    ref_e: FloatArray,
    pair_slot: int,
) -> None:
    """Safety-step and window metrics of one tick of a case in its session."""
    if t >= m.switch[i]:
        if ia[I_FIRST_AFTER] < 0:
            fa[F_DIRECTION] = math.copysign(1.0, m.final[i] - q)
            ia[I_FIRST_AFTER] = k
        d = fa[F_DIRECTION]
        fa[F_OVERSHOOT] = max(fa[F_OVERSHOOT], d * (q - m.final[i]))
        fa[F_PEAK] = max(fa[F_PEAK], d * v)
        outside = abs(q - m.final[i]) > m.tolerance[i]
        if outside:
            ia[I_LAST_OUT] = k
        ia[I_OUT_LAST] = 1 if outside else 0
    if t >= m.win_lo[i] and t <= m.win_hi[i]:
        fa[F_WIN_E] = max(fa[F_WIN_E], abs(e))
        if pair_slot >= 0:
            fa[F_WIN_DEV] = max(fa[F_WIN_DEV], abs(e - ref_e[pair_slot, k]))


S_TRIPPED, S_TRIP_T, S_TAU_TRIP, S_LAST_FRESH, S_LAST_TAU, S_CHECKS = range(6)
"""Entries of the kernel's supervisor state row."""


@njit(cache=True, inline="always")
def _wearer(w: WearerArrays, i: int, t: float, act: FloatArray) -> tuple[float, float]:
    """Wearer torque and EMG envelope; ``act`` = [activation, opposite muscle's activation], in place."""
    main, opp = parts.emg(w, i, t)
    act[0] = parts.activation(w, i, act[0], main)
    tau_h = w.gain[i] * act[0]
    if w.any_opposite:
        act[1] = parts.activation(w, i, act[1], opp)
        tau_h = tau_h - w.gain[i] * act[1]
    return tau_h, main


@njit(cache=True, inline="always")
def _supervise(
    sf: SafetyArrays, i: int, t: float, st: FloatArray, fresh: bool, q_des: float, tau: float, g: FloatArray,
    sv: FloatArray, ia: IntArray, ring: FloatArray,
) -> float:  # fmt: skip
    """Check, trip and safe stop of one tick; returns the torque to write."""
    if sf.enabled[i] and sv[S_TRIPPED] == 0.0:
        speed = parts.windowed_speed(ring, int(sv[S_CHECKS]), t, st[2])
        sv[S_CHECKS] += 1.0
        reason = parts.check(sf, i, t, sv[S_LAST_FRESH], st[2], st[3], speed, fresh, q_des, tau, g[0] + g[1] + g[2])
        if fresh or math.isnan(sv[S_LAST_FRESH]):
            sv[S_LAST_FRESH] = t
        if reason > 0:
            sv[S_TRIPPED] = 1.0
            sv[S_TRIP_T] = t
            sv[S_TAU_TRIP] = sv[S_LAST_TAU] if math.isfinite(sv[S_LAST_TAU]) else 0.0
            ia[I_REASON] = reason
    if sv[S_TRIPPED] != 0.0:
        return parts.safe_stop(sf, i, t - sv[S_TRIP_T], st[3], sv[S_TAU_TRIP])
    return tau


@njit(cache=True, inline="always")
def _accumulate(
    m: MetricArrays, fa: FloatArray, ia: IntArray, i: int, k: int, t: float, e: float, q: float, v: float,
    tau: float, tau_h: float, saturated: bool, fresh: bool, bits: int, g: FloatArray, ref_e: FloatArray,
    pair_slot: int,
) -> None:  # fmt: skip
    """Add one tick of a case still in its session to its metrics."""
    fa[F_SUM_E2] += e * e
    ia[I_TICKS] += 1
    fa[F_MAX_E] = max(fa[F_MAX_E], abs(e))
    fa[F_MAX_TAU] = max(fa[F_MAX_TAU], abs(tau))
    fa[F_MAX_TAU_H] = max(fa[F_MAX_TAU_H], abs(tau_h))
    if saturated:
        ia[I_SAT] += 1
    if not fresh:
        ia[I_STALE] += 1
    for j in range(3):
        ia[I_HITS + j] += (bits >> (j + 1)) & 1
        fa[F_GAINS + j] = g[j]
    _metrics(m, fa, ia, i, k, t, e, q, v, ref_e, pair_slot)


@njit(cache=True, inline="always")
def _fresh_accumulators() -> tuple[FloatArray, IntArray]:
    fa = np.zeros(N_FLOAT)
    fa[F_OVERSHOOT] = -np.inf
    fa[F_PEAK] = -np.inf
    fa[F_TRIP_T] = math.nan
    ia = np.zeros(N_INT, dtype=np.int64)
    ia[I_FIRST_AFTER] = -1
    ia[I_LAST_OUT] = -1
    return fa, ia


@njit(cache=True, parallel=True)
def _run_rows(
    rows: IntArray, p: PlantArrays, c: ControlArrays, tr: TrajArrays, w: WearerArrays, sn: SensorArrays,
    sf: SafetyArrays, m: MetricArrays, q0: FloatArray, qd0: FloatArray, facc: FloatArray, iacc: IntArray,
    n_steps: int, dt_s: float, substeps: int, rec: FloatArray, rec_slot: IntArray, ref_e: FloatArray,
    ref_slot: IntArray, pair_slot: IntArray,
) -> None:  # fmt: skip
    can = sn.stale.shape[1] > 1
    buf_size = sn.delay_steps.max() + 1
    for r in prange(rows.shape[0]):
        i = rows[r]
        q, qd = q0[i], qd0[i]
        karnopp = p.stick[i] or p.dev_friction[i] > 0.0 or p.dev_breakaway[i] > 0.0
        res = sn.res[i]
        m0 = np.floor(q / res + 0.5) * res if res > 0.0 else q
        st = np.empty(6)
        st[0], st[1], st[2], st[3], st[4], st[5] = m0, 0.0, m0, 0.0, 1.0, q
        mem = np.zeros(3)
        g = np.empty(3)
        g[0], g[1], g[2] = c.kp[i], c.ki[i], c.kd[i]
        buf, lag, drives, act = np.zeros(buf_size), np.zeros(1), np.zeros(substeps), np.zeros(2)
        sv = np.zeros(6)
        ring = np.zeros((SPEED_WINDOW_CHECKS, 2))
        sv[S_TRIP_T] = math.nan
        sv[S_LAST_FRESH] = math.nan
        fa, ia = _fresh_accumulators()
        for k in range(n_steps):
            t = k * dt_s
            fresh = _sense(sn, i, k, q, st, dt_s, can)
            q_des = parts.target(tr, i, k, t)
            if k == 0:
                mem[2] = q_des - st[2]
            tau, proxy, bits, saturated = parts.law(c, i, mem, g, q_des - st[2], st[2], q_des, dt_s)
            tau_h, emg_mv = _wearer(w, i, t, act)
            active = sv[S_TRIPPED] == 0.0
            tau = _supervise(sf, i, t, st, fresh, q_des, tau, g, sv, ia, ring)
            e = q_des - q
            if active:
                _accumulate(m, fa, ia, i, k, t, e, q, st[3], tau, tau_h, saturated, fresh, bits, g, ref_e, pair_slot[i])
            if ref_slot[i] >= 0:
                ref_e[ref_slot[i], k] = e
            sent = tau if math.isfinite(tau) else 0.0
            limit = p.torque_limit[i]
            sent = limit if sent > limit else (-limit if sent < -limit else sent)
            sv[S_LAST_TAU] = sent
            _actuate(sn, i, k, sent, buf, lag, tau_h, drives)
            j = rec_slot[i]
            if j >= 0:
                vals = (t, q_des, q, qd, st[2], st[3], proxy, tau, g[0], g[1], g[2], tau_h, emg_mv, 1.0 * bits,
                        1.0 if saturated else 0.0, 0.0 if fresh else 1.0, sv[S_TRIPPED], lag[0])  # fmt: skip
                for ci in range(N_SERIES):
                    rec[ci, j, k] = vals[ci]
            for j2 in range(substeps):
                q, qd = parts.plant_substep(p, i, q, qd, drives[j2], karnopp)
            if not (math.isfinite(q) and math.isfinite(qd)):
                ia[I_DIVERGED] = 1
        ia[I_TRIPPED] = 1 if sv[S_TRIPPED] != 0.0 else 0
        fa[F_TRIP_T] = sv[S_TRIP_T]
        facc[i, :] = fa
        iacc[i, :] = ia


def run(pk: Packed, n_steps: int, dt_s: float, substeps: int, record: IntArray) -> tuple[Accumulators, FloatArray]:
    """Simulate every case of ``pk``; same contract as :func:`control_core.batch.np_kernel.run`."""
    n = pk.q0.shape[0]
    c = pk.control
    facc = np.zeros((n, N_FLOAT))
    iacc = np.zeros((n, N_INT), dtype=np.int64)
    rec = np.zeros((N_SERIES, record.shape[0], n_steps))
    rec_slot = np.full(n, -1, dtype=np.int64)
    rec_slot[record] = np.arange(record.shape[0])
    pair = pk.metric.pair
    refs = np.unique(pair[pair >= 0])
    if np.any(pair[refs] >= 0):
        raise ValueError("a case referred to by pair_row must not have a pair_row itself")
    ref_slot = np.full(n, -1, dtype=np.int64)
    ref_slot[refs] = np.arange(refs.shape[0])
    ref_e = np.zeros((max(1, refs.shape[0]), n_steps if refs.shape[0] else 1))
    pair_slot = np.where(pair >= 0, ref_slot[np.maximum(pair, 0)], -1).astype(np.int64)
    first = np.flatnonzero(pair < 0).astype(np.int64)
    second = np.flatnonzero(pair >= 0).astype(np.int64)
    for rows in (first, second):
        if rows.shape[0]:
            _run_rows(
                rows, pk.plant, c, pk.traj, pk.wearer, pk.sensor, pk.safety, pk.metric, pk.q0, pk.qd0, facc, iacc,
                n_steps, dt_s, substeps, rec, rec_slot, ref_e, ref_slot, pair_slot,
            )  # fmt: skip
    return _accumulators(facc, iacc), rec


def _accumulators(f: FloatArray, i: IntArray) -> Accumulators:
    return Accumulators(
        sum_e2=f[:, F_SUM_E2], n_ticks=i[:, I_TICKS], max_e=f[:, F_MAX_E], max_tau=f[:, F_MAX_TAU],
        sat=i[:, I_SAT], hits=i[:, I_HITS : I_HITS + 3], gains=f[:, F_GAINS : F_GAINS + 3],
        direction=f[:, F_DIRECTION], overshoot=f[:, F_OVERSHOOT], peak=f[:, F_PEAK],
        first_after=i[:, I_FIRST_AFTER], last_out=i[:, I_LAST_OUT], out_last=i[:, I_OUT_LAST].astype(np.bool_),
        win_e=f[:, F_WIN_E], win_dev=f[:, F_WIN_DEV], max_tau_h=f[:, F_MAX_TAU_H], stale=i[:, I_STALE],
        tripped=i[:, I_TRIPPED].astype(np.bool_), trip_t=f[:, F_TRIP_T], reason=i[:, I_REASON],
        diverged=i[:, I_DIVERGED].astype(np.bool_),
    )  # fmt: skip
