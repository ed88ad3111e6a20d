"""Cases packed as arrays of shape (N,): what the kernels step.

Every derived constant is computed here with the same floating-point operations as the
scalar functions compute it inside their loops (``h * inv_j``, ``T + 2 H``, ...), so a
kernel that follows the scalar equations reproduces the scalar results.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from control_core.batch.spec import BatchCase
from control_core.controllers import ADAPTIVE_KINDS, CONTROLLER_KINDS, PROXY_KINDS
from control_core.trajectories import FadeIn, Hold, MinimumJerk, SafetyStep, Sine

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

TRAJ_SINE, TRAJ_SAFETY_STEP, TRAJ_HOLD, TRAJ_MIN_JERK, TRAJ_ARRAY = 0, 1, 2, 3, 4
"""Trajectory kind codes."""


class PlantArrays(NamedTuple):
    """Plant of eq. 1 per case, with the sub-step constants."""

    hinvj: FloatArray
    h: FloatArray
    tau_g: FloatArray
    coulomb: FloatArray
    viscous: FloatArray
    stiffness: FloatArray
    rest: FloatArray
    torque_limit: FloatArray
    inv_eps: FloatArray
    stick: BoolArray
    v_stick: FloatArray
    dev_friction: FloatArray
    dev_breakaway: FloatArray


class ControlArrays(NamedTuple):
    """Law parameters per case (kind codes index ``CONTROLLER_KINDS``)."""

    kind: IntArray
    adaptive: BoolArray
    proxy: BoolArray
    kp: FloatArray
    ki: FloatArray
    kd: FloatArray
    h: FloatArray
    t_plus_2h: FloatArray
    t_plus_h: FloatArray
    force: FloatArray
    torque_limit: FloatArray
    lam_p: FloatArray
    lam_i: FloatArray
    lam_d: FloatArray
    lo: FloatArray
    hi: FloatArray
    max_step: FloatArray


class TrajArrays(NamedTuple):
    """Trajectory parameters per case; ``target`` holds explicit q_des rows."""

    kind: IntArray
    centre: FloatArray
    amplitude: FloatArray
    period: FloatArray
    switch: FloatArray
    final: FloatArray
    mj_start: FloatArray
    mj_end: FloatArray
    mj_move: FloatArray
    mj_t0: FloatArray
    fade: FloatArray
    fade_start: FloatArray
    row: IntArray
    target: FloatArray


class WearerArrays(NamedTuple):
    """Wearer model per case; bursts padded to a common count (sign -1: opposite muscle)."""

    baseline: FloatArray
    emg_max: FloatArray
    f_act: FloatArray
    f_deact: FloatArray
    gain: FloatArray
    centre: FloatArray
    width: FloatArray
    amp: FloatArray
    sign: FloatArray
    any_opposite: bool


class SensorArrays(NamedTuple):
    """Encoder, velocity filter, noise, backlash, CAN faults and actuator delay/lag."""

    res: FloatArray
    alpha: FloatArray
    backlash_half: FloatArray
    delay_steps: IntArray
    lag_alpha: FloatArray
    vel_noise: FloatArray
    ang_noise: FloatArray
    group: IntArray
    vel_normal: FloatArray
    ang_normal: FloatArray
    stale: BoolArray


class SafetyArrays(NamedTuple):
    """Supervisor limits per case (``enabled`` False: no supervisor)."""

    enabled: BoolArray
    rom_lo: FloatArray
    rom_hi: FloatArray
    rom_min: FloatArray
    rom_max: FloatArray
    velocity: FloatArray
    tracking: FloatArray
    feedback_timeout: FloatArray
    damping: FloatArray
    damping_cap: FloatArray
    ramp: FloatArray
    hold: FloatArray


class MetricArrays(NamedTuple):
    """Metric options: safety-step switch/final (NaN: not a safety step), window, pair."""

    switch: FloatArray
    final: FloatArray
    tolerance: FloatArray
    win_lo: FloatArray
    win_hi: FloatArray
    pair: IntArray


class Packed(NamedTuple):
    """A whole batch as arrays, and its initial state."""

    plant: PlantArrays
    control: ControlArrays
    traj: TrajArrays
    wearer: WearerArrays
    sensor: SensorArrays
    safety: SafetyArrays
    metric: MetricArrays
    q0: FloatArray
    qd0: FloatArray


def _arr(values: Sequence[float]) -> FloatArray:
    return np.asarray(values, dtype=np.float64)


def pack_plant(cases: Sequence[BatchCase], dt_s: float, substeps: int) -> PlantArrays:
    """Plant arrays with ``hinvj = (dt / substeps) * (1 / J)``."""
    h = dt_s / substeps
    ps = [c.plant for c in cases]
    dev = [c.nonideal for c in cases]
    return PlantArrays(
        hinvj=_arr([h * (1.0 / p.inertia_kgm2) for p in ps]),
        h=np.full(len(ps), h),
        tau_g=_arr([p.gravity_torque_nm for p in ps]),
        coulomb=_arr([p.coulomb_nm for p in ps]),
        viscous=_arr([p.viscous_nm_s_rad for p in ps]),
        stiffness=_arr([p.stiffness_nm_rad for p in ps]),
        rest=_arr([p.rest_angle_rad for p in ps]),
        torque_limit=_arr([p.torque_limit_nm for p in ps]),
        inv_eps=_arr([1.0 / p.coulomb_smoothing_rad_s for p in ps]),
        stick=np.asarray([p.stick_slip for p in ps], dtype=np.bool_),
        v_stick=_arr([p.stick_velocity_rad_s for p in ps]),
        dev_friction=_arr([d.orthosis_friction_nm for d in dev]),
        dev_breakaway=_arr([d.breakaway_nm for d in dev]),
    )


def pack_control(cases: Sequence[BatchCase], dt_s: float) -> ControlArrays:
    """Law arrays; ``lo``, ``hi``, ``max_step`` are (N, 3) for Kp, Ki, Kd."""
    cs = [c.controller for c in cases]
    lims = [c.gain_limits for c in cs]
    gains = ("kp", "ki", "kd")
    return ControlArrays(
        kind=np.asarray([CONTROLLER_KINDS.index(c.kind) for c in cs], dtype=np.int64),
        adaptive=np.asarray([c.kind in ADAPTIVE_KINDS for c in cs], dtype=np.bool_),
        proxy=np.asarray([c.kind in PROXY_KINDS for c in cs], dtype=np.bool_),
        kp=_arr([c.kp for c in cs]),
        ki=_arr([c.ki for c in cs]),
        kd=_arr([c.kd for c in cs]),
        h=_arr([c.h_s for c in cs]),
        t_plus_2h=_arr([dt_s + 2.0 * c.h_s for c in cs]),
        t_plus_h=_arr([dt_s + c.h_s for c in cs]),
        force=_arr([min(c.force_limit_nm, c.torque_limit_nm) for c in cs]),
        torque_limit=_arr([c.torque_limit_nm for c in cs]),
        lam_p=_arr([c.adaptation.kp for c in cs]),
        lam_i=_arr([c.adaptation.ki for c in cs]),
        lam_d=_arr([c.adaptation.kd for c in cs]),
        lo=np.asarray([[getattr(lim, f"{g}_min") for g in gains] for lim in lims], dtype=np.float64),
        hi=np.asarray([[getattr(lim, f"{g}_max") for g in gains] for lim in lims], dtype=np.float64),
        max_step=np.asarray(
            [[getattr(lim, f"{g}_rate_max_per_s") * dt_s for g in gains] for lim in lims], dtype=np.float64
        ),
    )


def _traj_row(case: BatchCase) -> list[float]:
    """[kind, centre, amp, period, switch, final, mj_start, mj_end, mj_move, mj_t0, fade, fade_start]."""
    nan = math.nan
    traj = case.trajectory
    fade = [0.0, 0.0]
    if isinstance(traj, FadeIn):
        fade = [traj.fade_s, traj.start_angle_rad]
        traj = traj.inner
    no_mj = [nan, nan, nan, nan]
    if case.q_des_rad is not None:
        return [TRAJ_ARRAY, nan, nan, nan, nan, nan, *no_mj, 0.0, 0.0]
    if isinstance(traj, SafetyStep):
        head = [TRAJ_SAFETY_STEP, traj.centre_rad, traj.amplitude_rad, traj.period_s, traj.switch_time_s]
        return [*head, traj.final_rad, *no_mj, *fade]
    if isinstance(traj, Sine):
        return [TRAJ_SINE, traj.centre_rad, traj.amplitude_rad, traj.period_s, nan, nan, *no_mj, *fade]
    if isinstance(traj, Hold):
        return [TRAJ_HOLD, traj.angle_rad, 0.0, 1.0, nan, nan, *no_mj, *fade]
    if isinstance(traj, MinimumJerk):
        mj = [traj.start_rad, traj.end_rad, traj.move_time_s, traj.start_time_s]
        return [TRAJ_MIN_JERK, nan, nan, nan, nan, nan, *mj, *fade]
    raise TypeError(f"unsupported trajectory {type(traj).__name__}")


def pack_traj(cases: Sequence[BatchCase], n_steps: int) -> TrajArrays:
    """Trajectory arrays; explicit targets are stacked into ``target`` (rows, n_steps)."""
    m = np.asarray([_traj_row(c) for c in cases], dtype=np.float64).reshape(len(cases), 12)
    explicit = [c.q_des_rad for c in cases if c.q_des_rad is not None]
    target = np.zeros((max(1, len(explicit)), n_steps))
    row = np.full(len(cases), -1, dtype=np.int64)
    j = 0
    for i, c in enumerate(cases):
        if c.q_des_rad is not None:
            q = np.asarray(c.q_des_rad, dtype=np.float64)
            if q.shape[0] < n_steps:
                raise ValueError(f"case {i}: q_des_rad has {q.shape[0]} samples, the run needs {n_steps}")
            target[j] = q[:n_steps]
            row[i] = j
            j += 1
    names = ("centre", "amplitude", "period", "switch", "final", "mj_start", "mj_end", "mj_move", "mj_t0", "fade")
    cols = {name: m[:, j + 1].copy() for j, name in enumerate((*names, "fade_start"))}
    return TrajArrays(kind=m[:, 0].astype(np.int64), row=row, target=target, **cols)
