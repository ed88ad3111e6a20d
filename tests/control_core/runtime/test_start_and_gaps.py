"""A session's start and its reply gaps: no kick, on virtual time and on ``can-emulated``.

The claims (issue "safe on a real leg"): tick 0 is computed from a fresh reading taken
as the motor was enabled; the law's authority fades in; the largest tick-to-tick torque
step in the first 200 ms is under 1 N m and no larger than the steady state's; a stale
reading holds the output and the gap after it does not kick.

The logic is tested on virtual time (``tests.support.virtual_loop``), where a gap is
injected at an exact tick and nothing else can hold the loop up. The ``can-emulated``
start runs the real driver, bus and emulated motor in real time: it is in the small
real-time set (marked ``realtime``), retried once, then failed.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest

from control_core.actuators.base import ActuatorReading
from control_core.actuators.can.emulated import CanEmulatedActuator
from control_core.actuators.registry import create_actuator
from control_core.contract import EXERCISE_EXCLUDED, Outcome, SampleFlag
from control_core.plant import resting_angle_rad
from control_core.safety import SafetyLimits
from control_core.subject import subject_preset
from control_core.trajectories import Sine
from control_core.wind_down import WindDownParams
from tests.support.runtime import RunOutput, assert_safe_stop, collect, make_runner
from tests.support.virtual_loop import FaultScript, run_virtual

PLANT = subject_preset("A").plant()
REST_RAD = resting_angle_rad(PLANT)
START_WINDOW_S = 0.2
MAX_STEP_NM = 1.0


def _run(backend: str, seconds: float, **kwargs: Any) -> RunOutput:
    runner = make_runner(
        backend=backend,
        trajectory=Sine(duration_s=seconds),
        initial_angle_rad=REST_RAD,
        wind_down=WindDownParams(rest_angle_rad=REST_RAD),
        **kwargs,
    )
    runner.start()
    return collect(runner, timeout_s=seconds + 30.0)


def _assert_smooth_start(out: RunOutput) -> None:
    s = out.samples
    assert out.end.data["status"] == Outcome.COMPLETED, out.end.reason
    t, tau, flags = s["t_s"], s["tau_nm"], s["flags"].astype(int)
    # Tick 0 is computed from the enable's reading: the leg where it hangs, no torque yet.
    assert s["q_rad"][0] == pytest.approx(REST_RAD, abs=2e-3)
    assert tau[0] == 0.0
    assert flags[0] & SampleFlag.TORQUE_RAMP and not flags[0] & SampleFlag.STALE_FEEDBACK
    start = t <= START_WINDOW_S
    steps = np.abs(np.diff(tau))
    start_max = float(steps[start[1:]].max())
    steady = (t[1:] > 1.0) & ((flags[1:] & int(EXERCISE_EXCLUDED)) == 0)
    assert start_max < MAX_STEP_NM
    assert start_max <= float(steps[steady].max())


def test_the_start_is_smoother_than_the_steady_state_on_virtual_time() -> None:
    out = run_virtual(
        trajectory=Sine(duration_s=3.0),
        initial_angle_rad=REST_RAD,
        wind_down=WindDownParams(rest_angle_rad=REST_RAD),
    )
    assert not np.any(out.samples["flags"].astype(int) & SampleFlag.LATE_TICK)
    _assert_smooth_start(out)


@pytest.mark.realtime
@pytest.mark.flaky(reruns=1)
def test_the_start_is_smoother_than_the_steady_state_on_can_emulated() -> None:
    out = _run("can-emulated", 3.0)
    _assert_smooth_start(out)
    # Nothing waits between the enable and the first command (the 2 ms target is the
    # benchmark's, benchmarks/can_sessions.py; here only no waiting at all is checked).
    assert out.runner.first_command_delay_s < 0.05


class _SlowToFirstTick(CanEmulatedActuator):
    """Enabled, then kept from the loop for 50 ms: the enable's reading is stale at tick 0."""

    def _start(self) -> ActuatorReading:
        reading = super()._start()
        time.sleep(0.05)
        return reading


def test_a_stale_first_reading_is_refused_before_any_torque() -> None:
    emulated = create_actuator("can-emulated", plant=PLANT, initial_angle_rad=REST_RAD)
    assert isinstance(emulated, CanEmulatedActuator)
    actuator = _SlowToFirstTick(emulated.emulator)
    out = _run("can-emulated", 2.0, actuator=actuator, safety=SafetyLimits())
    s = out.samples
    assert out.end.data["status"] == Outcome.FAULTED
    # Tripped on tick 0, before the law's output was written; then the one safe stop.
    assert s["flags"][0].astype(int) & SampleFlag.SAFE_STOP
    assert s["tau_nm"][0] == 0.0, "torque computed from a stale reading"
    assert_safe_stop(out, "stale", trip_tick=0)
    assert not actuator.emulator.motor_mode


@pytest.mark.parametrize("silent_ticks", [5, 9])
def test_a_reply_gap_holds_the_output_and_does_not_kick(silent_ticks: int) -> None:
    gap_tick = 1500
    out = run_virtual(
        trajectory=Sine(duration_s=3.0),
        initial_angle_rad=REST_RAD,
        wind_down=WindDownParams(rest_angle_rad=REST_RAD),
        script=FaultScript(silent={gap_tick: silent_ticks}),
    )
    s = out.samples
    assert out.end.data["status"] == Outcome.COMPLETED, out.end.reason
    flags = s["flags"].astype(int)
    held = np.flatnonzero(flags & SampleFlag.HELD_OUTPUT)
    # Exactly the silent ticks are held, and flagged stale.
    assert held.tolist() == list(range(gap_tick, gap_tick + silent_ticks))
    assert np.all(flags[held] & SampleFlag.STALE_FEEDBACK)
    tau = s["tau_nm"]
    # Held: the torque does not change while the motor is silent.
    assert np.all(tau[held] == tau[gap_tick - 1])
    # Into the hold, through it, and the recovery: no kick.
    steps = np.abs(np.diff(tau[gap_tick - 1 : gap_tick + silent_ticks + 6]))
    assert steps.max() < MAX_STEP_NM, steps.round(3)


def test_a_gap_longer_than_the_feedback_timeout_trips_at_its_tick() -> None:
    gap_tick = 1500
    out = run_virtual(
        trajectory=Sine(duration_s=3.0),
        initial_angle_rad=REST_RAD,
        script=FaultScript(silent={gap_tick: 40}),
    )
    # The default timeout is 10 ms: the 11th silent tick trips, then the one safe stop.
    assert out.end.data["status"] == Outcome.FAULTED
    assert_safe_stop(out, "feedback stale", trip_tick=gap_tick + 11)
    first_stop = int(np.flatnonzero(out.samples["flags"].astype(int) & SampleFlag.SAFE_STOP)[0])
    assert gap_tick + 9 <= first_stop <= gap_tick + 11
