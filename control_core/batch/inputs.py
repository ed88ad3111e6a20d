"""Wearer, sensor, supervisor and metric arrays, and the seeded random inputs.

Random inputs (velocity and angle noise, lost or late CAN replies, random EMG bursts)
are drawn per noise group from ``numpy.random.default_rng([seed, group, stream])``, one
stream per effect: a case's inputs depend only on the seed and its group, not on the
other cases of its batch nor on which other effects are on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from control_core.batch.arrays import (
    FloatArray,
    MetricArrays,
    Packed,
    SafetyArrays,
    SensorArrays,
    WearerArrays,
    pack_control,
    pack_plant,
    pack_traj,
)
from control_core.batch.spec import BatchCase
from control_core.safety import SafetyLimits
from control_core.trajectories import FadeIn, SafetyStep

STREAM_VELOCITY_NOISE, STREAM_ANGLE_NOISE, STREAM_CAN, STREAM_BURSTS = 1, 2, 3, 4
"""Stream numbers of the random effects."""


def _rng(seed: int, group: int, stream: int) -> np.random.Generator:
    return np.random.default_rng([seed, group, stream])


def random_bursts(
    seed: int, group: int, rate_per_s: float, duration_s: float, max_mv: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Centres, amplitudes and signs (+1 the wearer's direction, -1 the other) of random bursts."""
    rng = _rng(seed, group, STREAM_BURSTS)
    count = int(rng.poisson(rate_per_s * duration_s)) if rate_per_s > 0.0 else 0
    centres = rng.uniform(0.0, duration_s, count)
    amps = rng.uniform(0.0, max_mv, count)
    signs = np.where(rng.random(count) < 0.5, -1.0, 1.0)
    return centres, amps, signs


def stale_ticks(
    seed: int, group: int, n_steps: int, drop_p: float, latency_s: float, jitter_s: float, timeout_s: float
) -> np.ndarray:
    """Ticks whose reply is lost or later than the timeout (tick 0 is always fresh)."""
    rng = _rng(seed, group, STREAM_CAN)
    lost = rng.random(n_steps) < drop_p
    late = latency_s + jitter_s * rng.standard_exponential(n_steps) > timeout_s
    stale = lost | late
    stale[0] = False
    return stale


def pack_wearer(cases: Sequence[BatchCase], dt_s: float, duration_s: float, seed: int) -> WearerArrays:
    """Wearer arrays with each case's bursts, its random bursts after them."""
    n = len(cases)
    bursts: list[list[tuple[float, float, float, float]]] = []
    for i, c in enumerate(cases):
        rows = [(b.centre_s, b.width_s, b.amplitude_mv, 1.0) for b in c.wearer.bursts]
        d = c.nonideal
        if d.random_bursts_per_s > 0.0:
            group = i if c.noise_group is None else c.noise_group
            cen, amp, sgn = random_bursts(seed, group, d.random_bursts_per_s, duration_s, d.random_burst_max_mv)
            rows += [
                (float(x), d.random_burst_width_s, float(a), float(s)) for x, a, s in zip(cen, amp, sgn, strict=True)
            ]
        bursts.append(rows)
    width = max(1, max(len(r) for r in bursts))
    table = np.zeros((4, n, width))
    table[1] = 1.0
    for i, rows in enumerate(bursts):
        for j, row in enumerate(rows):
            table[:, i, j] = row
    table[3][table[2] == 0.0] = 1.0
    ws = [c.wearer for c in cases]
    return WearerArrays(
        baseline=np.asarray([w.baseline_mv for w in ws], dtype=np.float64),
        emg_max=np.asarray([w.emg_max_mv for w in ws], dtype=np.float64),
        f_act=np.asarray([math.exp(-dt_s / w.activation_time_s) for w in ws], dtype=np.float64),
        f_deact=np.asarray([math.exp(-dt_s / w.deactivation_time_s) for w in ws], dtype=np.float64),
        gain=np.asarray([w.direction * w.max_torque_nm for w in ws], dtype=np.float64),
        centre=table[0].copy(),
        width=table[1].copy(),
        amp=table[2].copy(),
        sign=table[3].copy(),
        any_opposite=bool(np.any(table[3] < 0.0)),
    )


def _filter_alpha(cutoff_hz: float, dt_s: float) -> float:
    """Gain of the velocity low-pass as :func:`~control_core.plant.measure_step` computes it (0: off)."""
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz)) if cutoff_hz > 0.0 else 0.0


def pack_sensor(cases: Sequence[BatchCase], dt_s: float, substeps: int, n_steps: int, seed: int) -> SensorArrays:
    """Encoder, noise, backlash, CAN and actuator arrays, with the random draws they need."""
    n = len(cases)
    groups = np.asarray([i if c.noise_group is None else c.noise_group for i, c in enumerate(cases)], dtype=np.int64)
    uniq, inverse = np.unique(groups, return_inverse=True)
    dev = [c.nonideal for c in cases]
    first = {int(g): dev[int(np.flatnonzero(groups == g)[0])] for g in uniq}

    def draws(needed: bool, make: object) -> np.ndarray:
        if not needed:
            return np.zeros((1, 1))
        assert callable(make)
        return np.stack([make(int(g)) for g in uniq])

    h = dt_s / substeps
    vel = draws(
        any(d.velocity_noise_rad_s > 0 for d in dev),
        lambda g: _rng(seed, g, STREAM_VELOCITY_NOISE).standard_normal(n_steps),
    )
    ang = draws(
        any(d.angle_noise_rad > 0 for d in dev), lambda g: _rng(seed, g, STREAM_ANGLE_NOISE).standard_normal(n_steps)
    )
    can_on = any(d.can_faults for d in dev)
    stale = draws(
        can_on,
        lambda g: stale_ticks(
            seed,
            g,
            n_steps,
            first[g].can_drop_probability,
            first[g].can_latency_s,
            first[g].can_jitter_s,
            first[g].can_reply_timeout_s,
        ),
    ).astype(np.bool_)
    if can_on:
        for i, d in enumerate(dev):
            if d != first[int(groups[i])]:
                raise ValueError(f"case {i}: cases of one noise group must share their non-idealities")
    return SensorArrays(
        res=np.asarray([c.encoder.resolution_rad for c in cases], dtype=np.float64),
        alpha=np.asarray([_filter_alpha(c.encoder.velocity_cutoff_hz, dt_s) for c in cases], dtype=np.float64),
        backlash_half=np.asarray([0.5 * d.backlash_rad for d in dev], dtype=np.float64),
        delay_steps=np.asarray([round(d.actuator_delay_s / dt_s) for d in dev], dtype=np.int64),
        lag_alpha=np.asarray(
            [
                1.0 - math.exp(-2.0 * math.pi * d.torque_bandwidth_hz * h) if d.torque_bandwidth_hz > 0 else 0.0
                for d in dev
            ]
        ),
        vel_noise=np.asarray([d.velocity_noise_rad_s for d in dev], dtype=np.float64),
        ang_noise=np.asarray([d.angle_noise_rad for d in dev], dtype=np.float64),
        group=inverse.astype(np.int64) if (vel.size > 1 or ang.size > 1 or stale.size > 1) else np.zeros(n, np.int64),
        vel_normal=vel,
        ang_normal=ang,
        stale=stale,
    )


def pack_safety(cases: Sequence[BatchCase]) -> SafetyArrays:
    """Supervisor arrays; cases without limits get ``enabled`` False (and the defaults as filler:
    the kernels read a case's limits only when it is enabled)."""
    filler = SafetyLimits()
    lims = [c.safety or filler for c in cases]

    def col(name: str) -> FloatArray:
        return np.asarray([getattr(lim, name) for lim in lims], dtype=np.float64)

    return SafetyArrays(
        enabled=np.asarray([c.safety is not None for c in cases], dtype=np.bool_),
        rom_lo=np.asarray([lim.rom_min_rad - lim.rom_margin_rad for lim in lims], dtype=np.float64),
        rom_hi=np.asarray([lim.rom_max_rad + lim.rom_margin_rad for lim in lims], dtype=np.float64),
        rom_min=col("rom_min_rad"),
        rom_max=col("rom_max_rad"),
        velocity=col("velocity_limit_rad_s"),
        tracking=col("tracking_error_limit_rad"),
        feedback_timeout=col("feedback_timeout_s"),
        damping=col("damping_nm_s_rad"),
        damping_cap=col("damping_torque_max_nm"),
        ramp=col("ramp_s"),
        hold=col("damping_s"),
    )


def pack_metric(cases: Sequence[BatchCase]) -> MetricArrays:
    """Safety-step, window and pair options of the metrics."""
    nan = math.nan
    steps = [c.trajectory.inner if isinstance(c.trajectory, FadeIn) else c.trajectory for c in cases]
    n = len(cases)
    for i, c in enumerate(cases):
        if not -1 <= c.pair_row < n:
            raise ValueError(f"case {i}: pair_row {c.pair_row} is not a row of this batch")
    return MetricArrays(
        switch=np.asarray([s.switch_time_s if isinstance(s, SafetyStep) else nan for s in steps], dtype=np.float64),
        final=np.asarray([s.final_rad if isinstance(s, SafetyStep) else nan for s in steps], dtype=np.float64),
        tolerance=np.asarray([c.reach_tolerance_rad for c in cases], dtype=np.float64),
        win_lo=np.asarray([c.window_s[0] if c.window_s else nan for c in cases], dtype=np.float64),
        win_hi=np.asarray([c.window_s[1] if c.window_s else nan for c in cases], dtype=np.float64),
        pair=np.asarray([c.pair_row for c in cases], dtype=np.int64),
    )


def pack(cases: Sequence[BatchCase], *, dt_s: float, n_steps: int, substeps: int, seed: int) -> Packed:
    """Every array a kernel needs for ``cases``."""
    duration = (n_steps - 1) * dt_s
    return Packed(
        plant=pack_plant(cases, dt_s, substeps),
        control=pack_control(cases, dt_s),
        traj=pack_traj(cases, n_steps),
        wearer=pack_wearer(cases, dt_s, duration, seed),
        sensor=pack_sensor(cases, dt_s, substeps, n_steps, seed),
        safety=pack_safety(cases),
        metric=pack_metric(cases),
        q0=np.asarray([c.start_angle_rad() for c in cases], dtype=np.float64),
        qd0=np.asarray([c.initial_velocity_rad_s for c in cases], dtype=np.float64),
    )
