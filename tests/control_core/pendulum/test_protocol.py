"""Pendulum protocol: phase logic, settle test, per-tick controller and phase marking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control_core.contract import SampleFlag
from control_core.pendulum import (
    PHASE_MASK,
    PendulumPhase,
    PendulumProtocol,
    feasible_start_angle_rad,
    pendulum_init,
    pendulum_step,
    phase_flags,
    phases_from_flags,
    trials_from_phases,
)
from control_core.pendulum.protocol import (
    move_time_s,
    next_phase,
    phase_authority,
    phase_finished,
    phase_target,
)
from control_core.pendulum.settle import settle_init, settle_step
from control_core.safety import SafetyLimits
from control_core.subject import subject_preset
from control_core.validation import ParameterError

P = PendulumProtocol()


def test_lift_is_a_minimum_jerk_move_with_bounded_peak_speed() -> None:
    rest = -1.55
    duration = move_time_s(P, rest, P.start_angle_rad)
    assert duration == pytest.approx(1.875 * (P.start_angle_rad - rest) / P.max_lift_speed_rad_s)
    times = np.linspace(0.0, duration, 501)
    speeds = [phase_target(P, PendulumPhase.LIFT, t, rest, rest, rest)[1] for t in times]
    assert max(speeds) == pytest.approx(P.max_lift_speed_rad_s, rel=1e-3)
    assert phase_target(P, PendulumPhase.LIFT, 0.0, rest, rest, rest) == (rest, 0.0)
    end = phase_target(P, PendulumPhase.LIFT, duration, rest, rest, rest)
    assert end == pytest.approx((P.start_angle_rad, 0.0))
    # A short move keeps the minimum move time.
    assert move_time_s(P, -0.2, -0.15) == P.min_move_time_s


def test_targets_and_authority_of_each_phase() -> None:
    assert phase_target(P, PendulumPhase.HOLD, 0.3, -1.5, -1.5, -0.16) == (P.start_angle_rad, 0.0)
    # The release has no target: it follows the measured angle (zero tracking error).
    assert phase_target(P, PendulumPhase.RELEASE, 0.3, -0.15, -1.5, -0.9) == (-0.9, 0.0)
    assert phase_target(P, PendulumPhase.DONE, 0.3, -1.4, -1.5, -1.45) == (-1.5, 0.0)
    assert phase_authority(P, PendulumPhase.LIFT, 0.1) == 1.0
    assert phase_authority(P, PendulumPhase.RELEASE, 3.0) == 0.0
    assert phase_authority(P, PendulumPhase.RETURN, 0.0) == 0.0
    assert phase_authority(P, PendulumPhase.RETURN, 0.5 * P.return_ramp_s) == pytest.approx(0.5)
    assert phase_authority(P, PendulumPhase.RETURN, 10.0) == 1.0


def test_when_each_phase_ends() -> None:
    assert not phase_finished(P, PendulumPhase.HOLD, P.hold_s - 0.001, 0, 0, False)
    assert phase_finished(P, PendulumPhase.HOLD, P.hold_s, 0, 0, False)
    # Release: settled, but not before min_release_s; always at max_release_s.
    assert not phase_finished(P, PendulumPhase.RELEASE, P.min_release_s - 0.01, 0, 0, True)
    assert phase_finished(P, PendulumPhase.RELEASE, P.min_release_s, 0, 0, True)
    assert not phase_finished(P, PendulumPhase.RELEASE, P.max_release_s - 0.01, 0, 0, False)
    assert phase_finished(P, PendulumPhase.RELEASE, P.max_release_s, 0, 0, False)
    ret = move_time_s(P, -1.5, -1.55) + P.rest_s
    assert not phase_finished(P, PendulumPhase.RETURN, ret - 0.01, -1.5, -1.55, False)
    assert phase_finished(P, PendulumPhase.RETURN, ret, -1.5, -1.55, False)
    assert not phase_finished(P, PendulumPhase.DONE, 1e6, 0, 0, True)


def test_phase_sequence_through_every_trial() -> None:
    phase, trial, seen = PendulumPhase.LIFT, 0, []
    while phase is not PendulumPhase.DONE:
        seen.append((trial, phase.name))
        phase, trial = next_phase(phase, trial, 2)
    assert seen == [(t, n) for t in range(2) for n in ("LIFT", "HOLD", "RELEASE", "RETURN")]
    assert next_phase(PendulumPhase.DONE, 1, 2) == (PendulumPhase.DONE, 1)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"start_angle_rad": 0.3}, "start_angle_rad"),
        ({"swing_min_rad": 0.0, "swing_max_rad": -1.0}, "swing"),
        ({"trials": 0}, "trials"),
        ({"trials": 11}, "trials"),
        ({"min_release_s": 20.0}, "min_release_s"),
        ({"hold_s": -1.0}, "hold_s"),
        ({"kp_nm_rad": 0.0}, "kp_nm_rad"),
    ],
)
def test_bad_protocol_names_its_field(changes: dict[str, float], field: str) -> None:
    with pytest.raises(ParameterError) as info:
        PendulumProtocol(**changes)  # type: ignore[arg-type]
    assert info.value.field == field


def test_protocol_round_trips_through_json_and_widens_the_supervisor() -> None:
    assert PendulumProtocol(**P.to_dict()) == P
    limits = P.safety_limits(SafetyLimits())
    assert (limits.rom_min_rad, limits.rom_max_rad) == (P.swing_min_rad, P.swing_max_rad)
    assert limits.velocity_limit_rad_s == P.max_swing_speed_rad_s


def test_feasible_start_angle_is_lowered_for_a_heavy_leg() -> None:
    # A light leg can be held at the requested angle.
    assert feasible_start_angle_rad(P, 10.0, 2.0, -1.4, 18.0) == P.start_angle_rad
    q = feasible_start_angle_rad(P, 22.0, 6.0, -1.5, 18.0)
    assert q < P.start_angle_rad
    assert 22.0 * math.cos(q) + 6.0 * (q + 1.5) <= 0.8 * 18.0
    assert 22.0 * math.cos(q + 0.01) + 6.0 * (q + 0.01 + 1.5) > 0.8 * 18.0
    with pytest.raises(ParameterError, match="no start straighter than"):
        feasible_start_angle_rad(P, 200.0, 0.0, -1.5, 18.0)


def test_settle_test_needs_a_quiet_spell_of_settle_time() -> None:
    rng = np.random.default_rng(3)
    state = settle_init(-1.5)
    settled_at = None
    for k in range(2000):
        angle = -1.5 + rng.normal(0.0, 2e-4)  # at rest with sensor noise
        state, settled = settle_step(P, state, angle, rng.normal(0.0, 0.3), 0.001)
        if settled and settled_at is None:
            settled_at = k
    assert settled_at is not None
    assert P.settle_time_s <= (settled_at + 1) * 0.001 < P.settle_time_s + 0.3
    state = settle_init(-1.5)
    for k in range(3000):  # a slow oscillation never counts as settled
        state, settled = settle_step(P, state, -1.5 + 0.05 * math.sin(k * 0.006), 0.3 * math.cos(k * 0.006), 0.001)
        assert not settled


def test_controller_runs_the_phases_on_measured_state() -> None:
    plant = subject_preset("A").plant()
    protocol = PendulumProtocol(trials=1, hold_s=0.2)
    state = pendulum_init(0.0, -1.54)
    # Leg held still at rest: the lift starts, with the hold torque of the model as feed-forward.
    state, cmd = pendulum_step(protocol, plant, state, 0.0, -1.54, 0.0, 0.001)
    assert cmd.phase is PendulumPhase.LIFT and cmd.trial == 0 and not cmd.done
    expected = plant.gravity_torque_nm * math.cos(-1.54) + plant.stiffness_nm_rad * (-1.54 - plant.rest_angle_rad)
    assert cmd.torque_nm == pytest.approx(expected)
    lift_s = move_time_s(protocol, -1.54, protocol.start_angle_rad)
    state, cmd = pendulum_step(protocol, plant, state, lift_s, protocol.start_angle_rad, 0.0, 0.001)
    assert cmd.phase is PendulumPhase.HOLD and cmd.phase_changed
    state, cmd = pendulum_step(protocol, plant, state, lift_s + 0.2001, protocol.start_angle_rad, 0.0, 0.001)
    assert cmd.phase is PendulumPhase.RELEASE and cmd.torque_nm == 0.0 and cmd.authority == 0.0
    state, cmd = pendulum_step(protocol, plant, state, lift_s + 0.3, -0.6, -4.0, 0.001)
    assert cmd.phase is PendulumPhase.RELEASE and cmd.torque_nm == 0.0 and cmd.q_des_rad == -0.6


def test_phase_bits_round_trip_and_leave_the_contract_bits_alone() -> None:
    existing = 0
    for flag in SampleFlag:
        existing |= int(flag)
    assert existing & PHASE_MASK == 0
    flags = np.array([phase_flags(p) | int(SampleFlag.SAFE_STOP) for p in PendulumPhase])
    assert list(phases_from_flags(flags)) == [int(p) for p in PendulumPhase]
    with pytest.raises(ValueError):
        phase_flags(8)


def test_trials_are_numbered_from_each_lift() -> None:
    lift, hold, rel, ret = 1, 2, 3, 4
    phases = [0, lift, lift, hold, rel, rel, ret, lift, hold, rel, ret, 5]
    assert list(trials_from_phases(phases)) == [-1, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1]
