"""The pendulum protocol on a noisy, coarse encoder: the hold keeps its torque known.

Reproduces the refusal measured on random legs: with 0.5 mrad of angle noise the
derivative term of the hold, acting on the backward-difference velocity (0.7 rad/s of
noise), pushed a hold planned at 80 % of the torque limit into saturation, and the
identification refused "torque saturated in the known-torque segment" on 19 of 20 legs.
"""

from __future__ import annotations

import math

import numpy as np

from control_core.contract import SampleFlag
from control_core.pendulum.controller import VELOCITY_CUTOFF_HZ, filtered_velocity
from sessions.reports.pendulum import precheck
from testbed.sensor_conditions import AK_COUNTS_PER_REV, NOISE_RAD, Condition, random_legs, recorded_test


def test_a_hold_near_the_limit_is_never_saturated_by_angle_noise() -> None:
    noisy = Condition(counts_per_rev=AK_COUNTS_PER_REV, noise_rad=NOISE_RAD)
    for leg in random_legs(4, seed=1):
        record, _ = recorded_test(leg, noisy)
        flags = np.asarray(record.columns["flags"])
        assert not np.any(flags & int(SampleFlag.TORQUE_SATURATED)), leg.subject.code
        precheck(record)  # raises when a trial cannot be identified


def test_the_derivative_terms_velocity_is_low_passed_at_its_cutoff() -> None:
    dt = 0.001
    v = 0.0
    for _ in range(round(1.0 / (2.0 * math.pi * VELOCITY_CUTOFF_HZ) / dt)):
        v = filtered_velocity(v, 1.0, dt)
    assert 1.0 - 1.0 / math.e - 0.02 < v < 1.0 - 1.0 / math.e + 0.02  # one time constant
    assert filtered_velocity(math.nan, 0.5, dt) == 0.5


def test_the_recorded_velocity_stays_the_measured_one() -> None:
    leg = random_legs(1, seed=2)[0]
    record, _ = recorded_test(leg, Condition(noise_rad=NOISE_RAD))
    q, qd = np.asarray(record.columns["q_rad"]), np.asarray(record.columns["qd_rad_s"])
    np.testing.assert_allclose(qd[1:], np.diff(q) / 0.001, atol=1e-9)


def test_five_mrad_of_noise_does_not_fault_the_test() -> None:
    """With 5 mrad of angle noise every test faulted at once: the one-tick velocity (7 rad/s of
    noise) passed the supervisor's limit. It now checks the speed over 10 ms."""
    for leg in random_legs(3, seed=4):
        _, facts = recorded_test(leg, Condition(noise_rad=0.005))  # raises unless the test completed
        assert facts["samples"] > 10_000, leg.subject.code
