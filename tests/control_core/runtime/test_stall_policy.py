"""The stall policy: what a stall of the loop may cost is the leg's, not a tick count.

Stalls of 5, 15, 30 and 100 ms are injected at an exact tick (virtual time, the leg
moving on under the held command meanwhile) in every phase of a session: the start's
fade-in, the exercise, the wind-down and the pendulum test's free release. A stall is
ridden through when it is within the budget the leg's state allowed at the last command
(:meth:`SafetyLimits.stall_budget_s`), recorded as an event, and the session goes on;
beyond it the session ends in the safe stop with a reason a therapist can act on.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from control_core.contract import EventKind, Outcome, SampleFlag
from control_core.pendulum.plan import plan_pendulum
from control_core.pendulum.protocol import PendulumPhase, PendulumProtocol
from control_core.planner import default_safety
from control_core.runtime.timebase import VirtualTime
from control_core.safety import SafetyLimits, SafetySupervisor, held_command_acceleration_rad_s2
from control_core.subject import subject_preset
from control_core.trajectories import Hold, Sine
from tests.support.runtime import RunOutput, assert_safe_stop, collect
from tests.support.virtual_loop import FaultScript, run_virtual, runner_for, when

SUBJECT = subject_preset("A")
SAFETY = default_safety(SUBJECT)
STALLS_S = [0.005, 0.015, 0.030, 0.100]


def _stall_events(out: RunOutput) -> list[dict[str, float]]:
    return [e.data for e in out.events if e.kind == EventKind.STALL]


def _assert_ridden(out: RunOutput, stall_s: float, tick: int) -> None:
    """The session went on to its normal end; the stall is recorded."""
    assert out.end.data["status"] == Outcome.COMPLETED, out.end.reason
    flags = out.samples["flags"].astype(int)
    assert not np.any(flags & SampleFlag.SAFE_STOP)
    assert flags[tick + 1] & SampleFlag.LATE_TICK
    assert out.end.data["stalls_ridden"] == 1
    assert out.end.data["worst_stall_ms"] == pytest.approx(1000 * stall_s, abs=1.0)
    (event,) = _stall_events(out)
    assert event["stall_ms"] == pytest.approx(1000 * stall_s, abs=1.0)
    assert event["stall_ms"] <= event["budget_ms"]


def _assert_stopped_for_the_computer(out: RunOutput, tick: int) -> None:
    assert out.end.data["status"] == Outcome.FAULTED
    assert_safe_stop(out, "the computer was too busy", trip_tick=tick)
    assert "close other programs and start again" in out.end.reason
    assert "load average" in out.end.reason  # the machine's load at that moment
    assert not _stall_events(out)


def test_the_budget_is_the_legs_state_and_limits() -> None:
    limits = SafetyLimits(rom_min_rad=-1.5, rom_max_rad=0.0, rom_margin_rad=0.05, stall_acceleration_rad_s2=60.0)
    # At rest mid-range, the cap.
    assert limits.stall_budget_s(-0.8, 0.0) == limits.max_stall_s
    # Moving fast: the time to reach the velocity limit, (8 - 7.4) / 60 = 10 ms.
    assert limits.stall_budget_s(-0.8, 7.4) == pytest.approx(0.010)
    # Near the edge, moving toward it at 1 rad/s: 0.06 rad of room, 1 s + 30 s^2 = 0.06.
    assert limits.stall_budget_s(-0.01, 1.0) == pytest.approx((math.sqrt(1 + 2 * 60 * 0.06) - 1) / 60)
    # Moving away from that edge, it is still the nearer one: the knee can turn back.
    assert limits.stall_budget_s(-0.01, -1.0) == pytest.approx(math.sqrt(2 * 0.06 / 60), rel=1e-3)
    assert limits.stall_budget_s(0.2, 0.0) == 0.0
    assert limits.stall_budget_s(math.nan, 0.0) == 0.0


def test_the_subjects_acceleration_bound_comes_from_their_leg() -> None:
    plant = SUBJECT.plant()
    expected = (
        SUBJECT.torque_limit_nm
        + plant.gravity_torque_nm
        + plant.coulomb_nm
        + plant.stiffness_nm_rad * (SUBJECT.rom_max_rad - SUBJECT.rom_min_rad)
    ) / plant.inertia_kgm2
    assert SAFETY.stall_acceleration_rad_s2 == pytest.approx(expected)
    heavier = held_command_acceleration_rad_s2(
        inertia_kgm2=2 * plant.inertia_kgm2,
        torque_limit_nm=SUBJECT.torque_limit_nm,
        gravity_torque_nm=plant.gravity_torque_nm,
        coulomb_nm=plant.coulomb_nm,
        stiffness_nm_rad=plant.stiffness_nm_rad,
        rom_span_rad=1.8,
    )
    assert heavier == pytest.approx(expected / 2)


def test_a_leg_that_waits_for_its_command_is_given_the_cap() -> None:
    sup = SafetySupervisor(SAFETY, leg_moves_in_stall=False)
    args = {"fresh": True, "error_code": 0, "q_des_rad": -0.8, "torque_nm": 1.0, "gains_sum": 1.0}
    assert sup.check(1.0, -0.8, 7.9, **args) is None  # type: ignore[arg-type]
    assert sup.stall_budget_s == SAFETY.max_stall_s
    assert sup.check(1.05, -0.8, 7.9, stall_s=0.049, **args) is None  # type: ignore[arg-type]
    found = sup.check(1.2, -0.8, 7.9, stall_s=0.051, **args)  # type: ignore[arg-type]
    assert found is not None and "too busy" in found


def test_the_loops_own_stall_is_not_the_motors_silence() -> None:
    sup = SafetySupervisor(SAFETY)
    args = {"angle_rad": -0.8, "velocity_rad_s": 0.0, "error_code": 0, "q_des_rad": -0.8, "torque_nm": 1.0}
    assert sup.check(1.0, fresh=True, gains_sum=1.0, reading_time_s=1.0, **args) is None  # type: ignore[arg-type]
    # 30 ms later, after a 29 ms stall: the newest reading is the one from before it.
    assert sup.check(1.030, fresh=False, gains_sum=1.0, stall_s=0.029, **args) is None  # type: ignore[arg-type]
    # The motor then stays silent while the loop runs: stale after the timeout.
    assert sup.check(1.038, fresh=False, gains_sum=1.0, **args) is None  # type: ignore[arg-type]
    found = sup.check(1.042, fresh=False, gains_sum=1.0, **args)  # type: ignore[arg-type]
    assert found is not None and "feedback stale" in found


def _tracking(script: FaultScript | None = None) -> RunOutput:
    return run_virtual(trajectory=Sine(duration_s=2.0), safety=SAFETY, script=script, initial_angle_rad=-0.8)


def _phase_ticks() -> dict[str, int]:
    """Where a stall lands in each phase of the tracking session: the start's fade-in,
    the exercise (the sine at speed), the wind-down (found in a run without a stall: on
    virtual time every run is the same)."""
    flags = _tracking().samples["flags"].astype(int)
    wind_down = int(np.flatnonzero(flags & SampleFlag.WIND_DOWN)[0])
    return {"start": 200, "exercise": 1700, "wind-down": wind_down + 150}


PHASE_TICKS = _phase_ticks()


@pytest.mark.parametrize("stall_s", STALLS_S, ids=[f"{round(1000 * s)}ms" for s in STALLS_S])
@pytest.mark.parametrize("phase", list(PHASE_TICKS))
def test_a_stall_in_a_tracking_session(phase: str, stall_s: float) -> None:
    tick = PHASE_TICKS[phase]
    out = _tracking(FaultScript(stalls={tick: stall_s}))
    if stall_s <= 0.030:
        _assert_ridden(out, stall_s, tick)
        flags = out.samples["flags"].astype(int)
        if phase == "wind-down":
            assert flags[tick] & SampleFlag.WIND_DOWN
        # No jolt: from the held command the torque moves to the law's at a bounded rate.
        tau = out.samples["tau_nm"]
        step_nm = SAFETY.stall_recovery_nm_s * 0.001
        assert np.max(np.abs(np.diff(tau[tick - 1 : tick + 300]))) <= max(step_nm, 1.0) + 1e-9
    else:
        _assert_stopped_for_the_computer(out, tick)


def test_a_stall_beyond_the_budget_of_a_fast_leg_stops_it() -> None:
    # A stall ridden through above (30 ms) trips a leg moving close to its velocity
    # limit: a move with the limit at 3 rad/s, the fade-in taking the knee past 2 rad/s.
    safety = SAFETY.with_updates(velocity_limit_rad_s=3.0, tracking_error_limit_rad=1.5)
    trajectory = Hold(angle_rad=-0.2, duration_s=3.0)
    out = run_virtual(trajectory=trajectory, safety=safety, initial_angle_rad=-0.8)
    assert out.end.data["status"] == Outcome.COMPLETED, out.end.reason
    fast = int(np.argmax(np.abs(out.samples["qd_rad_s"])))
    budget = safety.stall_budget_s(float(out.samples["q_rad"][fast]), float(out.samples["qd_rad_s"][fast]))
    assert budget < 0.030
    stalled = run_virtual(
        trajectory=trajectory, safety=safety, initial_angle_rad=-0.8, script=FaultScript(stalls={fast + 1: 0.030})
    )
    _assert_stopped_for_the_computer(stalled, fast + 1)


PROTOCOL = PendulumProtocol(
    trials=1, hold_s=0.3, min_release_s=1.5, max_release_s=6.0, rest_s=0.2, max_lift_speed_rad_s=3.0
)


@pytest.mark.parametrize("stall_s", STALLS_S, ids=[f"{round(1000 * s)}ms" for s in STALLS_S])
def test_a_stall_during_the_pendulum_release(stall_s: float) -> None:
    plan = plan_pendulum(SUBJECT, PROTOCOL, backend="sim", wearer="relaxed")
    assert plan.initial_angle_rad is not None
    clock = VirtualTime()
    runner = runner_for(
        plan.run_config,
        SUBJECT.plant(),
        initial_angle_rad=plan.initial_angle_rad,
        torque_limit_nm=plan.run_config.torque_limit_nm,
        time=clock,
    )
    stalled_at: list[int] = []

    def stall() -> None:
        stalled_at.append(runner.actuator.reads)  # type: ignore[attr-defined]
        clock.stall(stall_s)

    # 150 ms into the swing, the knee moving fast.
    when(
        clock,
        lambda: getattr(runner.exercise, "phase", None) is PendulumPhase.RELEASE,
        lambda: clock.at(clock.elapsed_s + 0.15, stall),
    )
    runner.start()
    out = collect(runner, 60)
    (tick,) = stalled_at
    s = out.samples
    # The stall came after tick ``tick``'s command: its state set the budget.
    budget = plan.run_config.safety.stall_budget_s(float(s["q_rad"][tick]), float(s["qd_rad_s"][tick]))
    assert s["flags"].astype(int)[tick + 1] & SampleFlag.LATE_TICK
    assert abs(s["qd_rad_s"][tick]) > 1.0
    # The free swing writes zero torque: the motor holds zero through the stall too.
    assert s["tau_nm"][tick] == 0.0
    if stall_s <= budget:
        assert stall_s <= 0.030
        assert out.end.data["status"] == Outcome.COMPLETED, out.end.reason
        assert out.end.data["stalls_ridden"] == 1
    else:
        assert stall_s > 0.015
        assert out.end.data["status"] == Outcome.FAULTED
        assert_safe_stop(out, "the computer was too busy")
