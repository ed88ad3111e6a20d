"""The numpy back end: a Python loop over ticks, numpy over cases.

Each tick follows :func:`control_core.simulate.simulate` (measure -> target -> law ->
wearer -> supervisor -> actuator -> plant), with the non-idealities inserted where the
device has them. Targets and EMG envelopes are evaluated for blocks of ticks at once.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from control_core.batch import np_device as dev
from control_core.batch import np_laws as laws
from control_core.batch.arrays import BoolArray, FloatArray, IntArray, Packed, SensorArrays
from control_core.batch.result import RAW_SERIES, Accumulators, new_accumulators

BLOCK = 256
"""Ticks per block of precomputed targets and EMG envelopes."""


class Sense(NamedTuple):
    """Sensor memory: estimator angle/velocity, what the law sees, ticks since fresh, play."""

    m_angle: FloatArray
    m_vel: FloatArray
    seen_q: FloatArray
    seen_v: FloatArray
    age: FloatArray
    play: FloatArray


def sense(pk: Packed, s: Sense, q: FloatArray, k: int, dt_s: float, can: bool) -> tuple[Sense, BoolArray]:
    """Backlash, noise, quantisation, differentiation and CAN faults of one tick."""
    sn = pk.sensor
    play = np.minimum(np.maximum(s.play, q - sn.backlash_half), q + sn.backlash_half)
    x = play
    if sn.ang_normal.size > 1:
        x = x + sn.ang_noise * sn.ang_normal[sn.group, k]
    with np.errstate(invalid="ignore", divide="ignore"):
        qm = np.where(sn.res > 0.0, np.floor(x / np.where(sn.res > 0.0, sn.res, 1.0) + 0.5) * sn.res, x)
        raw = (qm - s.m_angle) / (dt_s * s.age) if can else (qm - s.m_angle) / dt_s
    vel = np.where(sn.alpha > 0.0, s.m_vel + sn.alpha * (raw - s.m_vel), raw)
    seen_v = vel + sn.vel_noise * sn.vel_normal[sn.group, k] if sn.vel_normal.size > 1 else vel
    if not can:
        return Sense(qm, vel, qm, seen_v, s.age, play), np.ones(q.shape[0], dtype=np.bool_)
    stale = sn.stale[sn.group, k]
    fresh = ~stale
    return (
        Sense(
            np.where(fresh, qm, s.m_angle),
            np.where(fresh, vel, s.m_vel),
            np.where(fresh, qm, s.seen_q),
            np.where(fresh, seen_v, s.seen_v),
            np.where(fresh, 1.0, s.age + 1.0),
            play,
        ),
        fresh,
    )


def law_step(
    pk: Packed, st: laws.LawState, q_des: FloatArray, q_seen: FloatArray, dt_s: float
) -> tuple[laws.LawState, laws.LawOutput]:
    """Both law families, each where its cases are (computed on all cases when mixed)."""
    c = pk.control
    proxy = c.proxy
    with np.errstate(all="ignore"):
        if np.all(proxy):
            return laws.psmc(c, st, q_des, q_seen, dt_s)
        if not np.any(proxy):
            return laws.pid(c, st, q_des, q_seen, dt_s)
        sp, op = laws.psmc(c, st, q_des, q_seen, dt_s)
        si, oi = laws.pid(c, st, q_des, q_seen, dt_s)
    col = proxy[:, None]
    state = laws.LawState(*(np.where(col if a.ndim == 2 else proxy, a, b) for a, b in zip(sp, si, strict=True)))
    out = laws.LawOutput(*(np.where(proxy, a, b) for a, b in zip(op, oi, strict=True)))
    return state, out


def accumulate(
    pk: Packed,
    acc: Accumulators,
    k: int,
    t: float,
    active: BoolArray,
    e: FloatArray,
    q: FloatArray,
    v: FloatArray,
    tau: FloatArray,
    out: laws.LawOutput,
    gains: FloatArray,
    tau_h: FloatArray,
    fresh: BoolArray,
) -> None:
    """Add one tick to the metrics of the cases still in their session."""
    m = pk.metric
    ae = np.abs(e)
    acc.sum_e2[active] += (e * e)[active]
    acc.n_ticks[active] += 1
    np.maximum(acc.max_e, np.where(active, ae, 0.0), out=acc.max_e)
    np.maximum(acc.max_tau, np.where(active, np.abs(tau), 0.0), out=acc.max_tau)
    np.maximum(acc.max_tau_h, np.where(active, np.abs(tau_h), 0.0), out=acc.max_tau_h)
    acc.sat[active & out.saturated] += 1
    acc.stale[active & ~fresh] += 1
    for j in range(3):
        acc.hits[:, j] += active & ((out.bits >> (j + 1)) & 1).astype(np.bool_)
    acc.gains[active] = gains[active]
    with np.errstate(invalid="ignore"):
        after = active & (t >= m.switch)
        if np.any(after):
            first = after & (acc.first_after < 0)
            acc.direction[first] = np.copysign(1.0, m.final - q)[first]
            acc.first_after[first] = k
            np.maximum(acc.overshoot, np.where(after, acc.direction * (q - m.final), -np.inf), out=acc.overshoot)
            np.maximum(acc.peak, np.where(after, acc.direction * v, -np.inf), out=acc.peak)
            outside = np.abs(q - m.final) > m.tolerance
            acc.last_out[after & outside] = k
            acc.out_last[after] = outside[after]
        win = active & (t >= m.win_lo) & (t <= m.win_hi)
    if np.any(win):
        np.maximum(acc.win_e, np.where(win, ae, 0.0), out=acc.win_e)
        paired = win & (m.pair >= 0)
        if np.any(paired):
            dev_e = np.abs(e - e[np.maximum(m.pair, 0)])
            np.maximum(acc.win_dev, np.where(paired, dev_e, 0.0), out=acc.win_dev)


def run(pk: Packed, n_steps: int, dt_s: float, substeps: int, record: IntArray) -> tuple[Accumulators, FloatArray]:
    """Simulate every case of ``pk`` for ``n_steps`` ticks.

    Returns:
        The accumulators and the series of the ``record`` cases, shape
        (len(RAW_SERIES), len(record), n_steps).
    """
    n = pk.q0.shape[0]
    c, p, sn = pk.control, pk.plant, pk.sensor
    gains0 = np.stack([c.kp, c.ki, c.kd], axis=1)
    acc = new_accumulators(n, gains0)
    rec = np.zeros((len(RAW_SERIES), record.shape[0], n_steps))
    q, qd = pk.q0.copy(), pk.qd0.copy()
    res_ok = sn.res > 0.0
    m0 = np.where(res_ok, np.floor(q / np.where(res_ok, sn.res, 1.0) + 0.5) * sn.res, q)
    s = Sense(m0, np.zeros(n), m0, np.zeros(n), np.ones(n), q.copy())
    st = laws.LawState(np.zeros(n), np.zeros(n), np.zeros(n), gains0)
    act_main, act_opp = np.zeros(n), np.zeros(n)
    sup = dev.Supervision.start(n)
    safety_on = bool(np.any(pk.safety.enabled))
    can = sn.stale.size > 1
    delay_buf = np.zeros((int(sn.delay_steps.max(initial=0)) + 1, n))
    lag_on = bool(np.any(sn.lag_alpha > 0.0))
    tau_act = np.zeros(n)
    last_tau = np.zeros(n)
    karnopp = p.stick | (p.dev_friction > 0.0) | (p.dev_breakaway > 0.0)
    any_k, any_t = bool(np.any(karnopp)), bool(not np.all(karnopp))
    for k0 in range(0, n_steps, BLOCK):
        k1 = min(n_steps, k0 + BLOCK)
        qdes_blk = laws.targets(pk.traj, k0, k1, dt_s)
        emg_blk, opp_blk = laws.emg(pk.wearer, k0, k1, dt_s)
        for k in range(k0, k1):
            t = k * dt_s
            q_des = qdes_blk[k - k0]
            s, fresh = sense(pk, s, q, k, dt_s, can)
            if k == 0:
                st = st._replace(e_prev=q_des - s.seen_q)
            st, out = law_step(pk, st, q_des, s.seen_q, dt_s)
            act_main, act_opp, tau_h = _wearer(pk, act_main, act_opp, emg_blk[k - k0], opp_blk[k - k0])
            active = ~sup.tripped
            tau = out.torque
            if safety_on:
                sup = dev.supervise(
                    pk.safety, sup, t, s.seen_q, s.seen_v, fresh, q_des, tau, st.gains.sum(axis=1), last_tau
                )
                if np.any(sup.tripped):
                    tau = np.where(sup.tripped, dev.safe_stop(pk.safety, sup, t, s.seen_v), tau)
            e = q_des - q
            accumulate(pk, acc, k, t, active, e, q, s.seen_v, tau, out, st.gains, tau_h, fresh)
            sent = np.where(np.isfinite(tau), tau, 0.0)
            sent = np.minimum(np.maximum(sent, -p.torque_limit), p.torque_limit)
            last_tau = sent
            tau_act, drives = _actuate(sn, k, sent, delay_buf, tau_act, tau_h, substeps, lag_on)
            if record.shape[0]:
                g = st.gains
                cols = (q_des, q, qd, s.seen_q, s.seen_v, out.proxy, tau, g[:, 0], g[:, 1], g[:, 2], tau_h,
                        emg_blk[k - k0], out.bits, out.saturated, ~fresh, sup.tripped, tau_act)  # fmt: skip
                rec[0, :, k] = t
                for ci, col in enumerate(cols):
                    rec[ci + 1, :, k] = col[record]
            with np.errstate(all="ignore"):
                q, qd = dev.plant_substeps(p, q, qd, drives, karnopp, any_t, any_k)
            bad = ~(np.isfinite(q) & np.isfinite(qd))
            if np.any(bad):
                acc.diverged[bad] = True
    _close(acc, sup)
    return acc, rec


def _wearer(
    pk: Packed, act_main: FloatArray, act_opp: FloatArray, emg_mv: FloatArray, opp_mv: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Activations of the wearer's muscle and of the opposite one, and the wearer's torque."""
    act_main = laws.activation(pk.wearer, act_main, emg_mv)
    tau_h = pk.wearer.gain * act_main
    if pk.wearer.any_opposite:
        act_opp = laws.activation(pk.wearer, act_opp, opp_mv)
        tau_h = tau_h - pk.wearer.gain * act_opp
    return act_main, act_opp, tau_h


def _actuate(
    sn: SensorArrays, k: int, sent: FloatArray, buf: FloatArray, tau_act: FloatArray, tau_h: FloatArray,
    substeps: int, lag_on: bool,
) -> tuple[FloatArray, list[FloatArray]]:  # fmt: skip
    """Delay (ring buffer ``buf``, in place) and torque loop; the joint torque and each sub-step's drive."""
    command = sent
    if buf.shape[0] > 1:
        size = buf.shape[0]
        buf[k % size] = sent
        command = buf[(k - sn.delay_steps) % size, np.arange(sent.shape[0])]
        command = np.where(k >= sn.delay_steps, command, 0.0)
    if lag_on:
        return dev.lagged_drives(tau_act, command, sn.lag_alpha, tau_h, substeps)
    return command, [command + tau_h] * substeps


def _close(acc: Accumulators, sup: dev.Supervision) -> None:
    acc.tripped[:] = sup.tripped
    acc.trip_t[:] = sup.trip_t
    acc.reason[:] = sup.reason
