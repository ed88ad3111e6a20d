"""The joint angle refined inside the reply's quantisation cell."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from control_core.actuators.can.codec import P_BITS, V_BITS, motor_ranges, pack_reply, quantum, unpack_reply
from control_core.actuators.can.position_cell import refine_angle

RANGES = motor_ranges("AK80-9")
STEP = quantum(RANGES.p_min_rad, RANGES.p_max_rad, P_BITS)
V_STEP = quantum(RANGES.v_min_rad_s, RANGES.v_max_rad_s, V_BITS)


def _decode(angle_rad: float, velocity_rad_s: float) -> tuple[float, float]:
    reply = unpack_reply(RANGES, pack_reply(RANGES, 1, angle_rad, velocity_rad_s, 0.0, 25.0, 0))
    return reply.position_rad, reply.velocity_rad_s


@given(
    previous=st.floats(-12.0, 12.0) | st.just(math.nan),
    measured=st.floats(-12.0, 12.0),
    v0=st.floats(-40.0, 40.0),
    v1=st.floats(-40.0, 40.0),
    dt=st.floats(-1.0, 1.0),
)
def test_the_estimate_never_leaves_the_cell(previous: float, measured: float, v0: float, v1: float, dt: float) -> None:
    estimate = refine_angle(previous, v0, measured, v1, dt, STEP, V_STEP)
    assert measured <= estimate <= measured + STEP


def test_on_a_sine_the_estimate_is_smoother_than_the_raw_angle() -> None:
    rng = np.random.default_rng(7)
    t = np.cumsum(0.001 + rng.uniform(0.0, 0.0003, 4000))
    w = 2 * math.pi * 0.8
    true = -1.0 + 0.7 * np.sin(w * t)
    speed = 0.7 * w * np.cos(w * t)
    estimate, raw = [], []
    prev, prev_v, prev_t = math.nan, 0.0, 0.0
    for ti, qi, vi in zip(t, true, speed, strict=True):
        p, v = _decode(float(qi), float(vi))
        prev = refine_angle(prev, prev_v, p, v, float(ti - prev_t), STEP, V_STEP)
        prev_v, prev_t = v, float(ti)
        estimate.append(prev)
        raw.append(p)
    err = np.array(estimate[1:]) - true[1:]
    raw_err = np.array(raw[1:]) - true[1:]
    # The raw angle's error jumps by a whole step; the estimate's hardly moves.
    assert np.abs(np.diff(raw_err)).max() == pytest.approx(STEP, rel=0.05)
    assert np.abs(np.diff(err)).max() < 0.25 * STEP
    assert np.abs(err).max() <= STEP


def test_without_history_or_after_a_long_gap_the_cell_middle_is_used() -> None:
    assert refine_angle(math.nan, 0.0, 1.0, 0.0, 0.001, STEP, V_STEP) == 1.0 + 0.5 * STEP
    assert refine_angle(1.0, 5.0, 1.0, 5.0, 0.2, STEP, V_STEP) == 1.0 + 0.5 * STEP
