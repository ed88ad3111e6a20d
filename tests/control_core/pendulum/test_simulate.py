"""Offline pendulum sessions: phases, sample rows, encoder, noise, delay and safe stops."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from control_core.contract import SAMPLE_FIELDS, SampleFlag
from control_core.pendulum import (
    PendulumPhase,
    PendulumProtocol,
    PendulumRecording,
    PendulumSimConfig,
    phases_from_flags,
    rest_angle_rad,
    simulate_pendulum,
    trials_from_phases,
)
from control_core.pendulum.recorded import pendulum_trials
from control_core.plant import EncoderParams
from control_core.subject import SubjectParams, subject_preset
from control_core.validation import ParameterError

PLANT_A = subject_preset("A").plant()


@pytest.fixture(scope="module")
def session_a() -> PendulumRecording:
    return simulate_pendulum(PendulumProtocol(trials=3), PendulumSimConfig(plant=PLANT_A))


def test_every_trial_runs_lift_hold_release_return_in_order(session_a: PendulumRecording) -> None:
    assert session_a.outcome == "completed"
    assert sorted(set(session_a.trial.tolist())) == [0, 1, 2]
    for k in range(3):
        phases = session_a.phase[session_a.trial == k]
        runs = [int(p) for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
        assert runs == [PendulumPhase.LIFT, PendulumPhase.HOLD, PendulumPhase.RELEASE, PendulumPhase.RETURN]
    # The phase bits of the flags say the same as the extra arrays.
    flags = session_a.columns["flags"]
    np.testing.assert_array_equal(phases_from_flags(flags), session_a.phase)
    np.testing.assert_array_equal(trials_from_phases(phases_from_flags(flags)), session_a.trial)


def test_rows_follow_the_sample_contract(session_a: PendulumRecording) -> None:
    rows = session_a.rows()
    assert len(rows) == len(session_a) and len(rows[0]) == len(SAMPLE_FIELDS)
    ticks = session_a.columns["tick"]
    np.testing.assert_array_equal(ticks, np.arange(len(ticks)))
    np.testing.assert_allclose(session_a.columns["t_s"], ticks * 0.001)
    release = session_a.phase == PendulumPhase.RELEASE
    assert np.all(session_a.columns["tau_nm"][release] == 0.0)  # zero commanded torque
    assert np.all(session_a.columns["tau_nm"][~release][: len(rows) // 10] != 0.0)
    assert not np.any(session_a.columns["flags"] & (SampleFlag.SAFE_STOP | SampleFlag.TORQUE_SATURATED))
    # Encoder 2^17 counts/rev: every measured angle is a whole number of counts.
    counts = session_a.columns["q_rad"] / (2 * math.pi / 2**17)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)


def test_the_leg_is_lifted_held_and_returned(session_a: PendulumRecording) -> None:
    protocol = PendulumProtocol()
    q, phase = session_a.true_angle_rad, session_a.phase
    hold = q[(session_a.trial == 0) & (phase == PendulumPhase.HOLD)]
    assert np.max(np.abs(hold - protocol.start_angle_rad)) < 0.01
    lift = np.flatnonzero((session_a.trial == 0) & (phase == PendulumPhase.LIFT))
    speed = np.abs(np.diff(q[lift])) / 0.001
    assert np.max(speed) < 1.1 * protocol.max_lift_speed_rad_s
    rest = rest_angle_rad(PLANT_A)
    assert q[0] == pytest.approx(rest, abs=1e-9)
    assert q[-1] == pytest.approx(rest, abs=0.01)


def test_release_ends_when_the_leg_has_settled(session_a: PendulumRecording) -> None:
    protocol = PendulumProtocol()
    for trial in pendulum_trials(session_a.columns):
        assert protocol.min_release_s <= trial.release.duration_s < protocol.max_release_s
        tail = trial.release.angle_rad[-int(protocol.settle_time_s * 1000) :]
        assert np.ptp(tail) < 2 * protocol.settle_angle_rad


def test_a_10_s_release_simulates_in_well_under_a_second() -> None:
    protocol = PendulumProtocol(trials=1, min_release_s=10.0, max_release_s=10.0)
    began = time.process_time()
    rec = simulate_pendulum(protocol, PendulumSimConfig(plant=PLANT_A))
    cpu_s = time.process_time() - began
    assert np.count_nonzero(rec.phase == PendulumPhase.RELEASE) == pytest.approx(10_000, abs=2)
    assert cpu_s < 0.8  # the whole trial (lift, hold, 10 s release, return): ~14 s simulated


def test_noise_and_actuator_delay() -> None:
    protocol = PendulumProtocol(trials=1)
    exact = simulate_pendulum(protocol, PendulumSimConfig(plant=PLANT_A, encoder=EncoderParams(counts_per_rev=0)))
    noisy = simulate_pendulum(
        protocol, PendulumSimConfig(plant=PLANT_A, encoder=EncoderParams(counts_per_rev=0), noise_rad=1e-3, seed=5)
    )
    n = min(len(exact), len(noisy))
    error = noisy.columns["q_rad"][:n] - noisy.true_angle_rad[:n]
    assert np.std(error) == pytest.approx(1e-3, rel=0.05)
    np.testing.assert_array_equal(exact.columns["q_rad"], exact.true_angle_rad)
    delayed = simulate_pendulum(protocol, PendulumSimConfig(plant=PLANT_A, actuator_delay_ticks=1))
    base = simulate_pendulum(protocol, PendulumSimConfig(plant=PLANT_A))
    assert delayed.outcome == base.outcome == "completed"
    # The first tick's torque acts one tick late: the leg has not moved at tick 1 yet.
    assert delayed.true_angle_rad[1] == delayed.true_angle_rad[0]
    assert base.true_angle_rad[1] != base.true_angle_rad[0]


def test_estop_during_the_release_ends_with_a_safe_stop() -> None:
    protocol = PendulumProtocol(trials=2)
    rec = simulate_pendulum(protocol, PendulumSimConfig(plant=PLANT_A, estop_at_s=4.0))
    assert rec.outcome == "faulted" and "e-stop" in rec.reason
    stopped = (rec.columns["flags"] & SampleFlag.SAFE_STOP) != 0
    assert stopped.any() and rec.columns["t_s"][stopped][0] == pytest.approx(4.0)
    assert rec.columns["t_s"][-1] < 4.1  # the short e-stop profile, then the session ends
    assert rec.phase[-1] == PendulumPhase.RELEASE


def test_swing_beyond_the_range_of_motion_trips_the_supervisor() -> None:
    protocol = PendulumProtocol(trials=1, swing_min_rad=-1.9)
    rec = simulate_pendulum(protocol, PendulumSimConfig(plant=PLANT_A))
    assert rec.outcome == "faulted" and "range of motion" in rec.reason
    assert np.min(rec.columns["q_rad"]) < -1.9


def test_a_leg_too_heavy_for_the_start_angle_saturates_the_actuator() -> None:
    heavy = SubjectParams(code="H", body_mass_kg=110.0, height_m=1.95, stiffness_nm_rad=6.0).plant()
    rec = simulate_pendulum(PendulumProtocol(trials=1, start_angle_rad=-0.1), PendulumSimConfig(plant=heavy))
    saturated = (rec.columns["flags"] & SampleFlag.TORQUE_SATURATED) != 0
    assert saturated.any()
    assert np.max(np.abs(rec.columns["tau_nm"])) == heavy.torque_limit_nm


def test_bad_configuration_names_its_field() -> None:
    with pytest.raises(ParameterError) as info:
        PendulumSimConfig(plant=PLANT_A, actuator_delay_ticks=-1)
    assert info.value.field == "actuator_delay_ticks"
    with pytest.raises(ParameterError) as info:
        PendulumSimConfig(plant=PLANT_A, noise_rad=-1.0)
    assert info.value.field == "noise_rad"
