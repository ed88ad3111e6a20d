"""Realistic synthetic samples, for the benchmark, the tests and demos without a loop.

A sine tracked with a lag, quantised encoder noise, a noisy torque, slowly adapting
gains, a simulated wearer torque and a KP_LIMIT episode of 0.5 s every 30 s.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from control_core.contract import SampleFlag

ENCODER_STEP_RAD = 2 * math.pi / 2**16
"""Resolution of the simulated 16-bit encoder."""


def synthetic_block(
    start_tick: int, n: int, period_s: float = 0.001, rng: np.random.Generator | None = None
) -> np.ndarray:
    """``n`` samples from ``start_tick`` on as an (n, 12) float64 array in ``SAMPLE_FIELDS`` order.

    ``t_s`` is ``tick * period_s`` exactly, as the control loop writes it.
    """
    rng = np.random.default_rng(start_tick) if rng is None else rng
    tick = np.arange(start_tick, start_tick + n)
    t = tick * period_s
    w = 2 * np.pi * 0.25
    q_des = -0.8 + 0.5 * np.sin(w * t)
    lag = 0.004 * np.cos(w * t)
    q = np.round((q_des - lag + rng.normal(0, 3e-4, n)) / ENCODER_STEP_RAD) * ENCODER_STEP_RAD
    qd = 0.5 * w * np.cos(w * t) + rng.normal(0, 0.05, n)
    tau = 6.0 * np.cos(q) + 40.0 * (q_des - q) + rng.normal(0, 0.05, n)
    proxy = q_des - 0.5 * lag
    kp = 40.0 + 5.0 * np.sin(2 * np.pi * 0.01 * t)
    ki = 2.0 + 0.2 * np.sin(2 * np.pi * 0.013 * t)
    kd = np.full(n, 1.5)
    tau_h = 0.3 * np.sin(2 * np.pi * 0.7 * t) + rng.normal(0, 0.02, n)
    flags = np.where((t % 30.0) < 0.5, int(SampleFlag.KP_LIMIT), 0)
    return np.column_stack((tick, t, q_des, q, qd, tau, proxy, kp, ki, kd, tau_h, flags)).astype(np.float64)


def sample_block(
    start_tick: int, n: int, period_s: float = 0.001, rng: np.random.Generator | None = None
) -> list[tuple[Any, ...]]:
    """``n`` sample tuples (``SAMPLE_FIELDS`` order) from ``start_tick`` on (see :func:`synthetic_block`)."""
    block = synthetic_block(start_tick, n, period_s, rng)
    columns: list[list[Any]] = [block[:, 0].astype(np.int64).tolist(), block[:, 1].tolist()]
    columns += [block[:, i].tolist() for i in range(2, 11)]
    columns.append(block[:, 11].astype(np.int64).tolist())
    return list(zip(*columns, strict=True))
