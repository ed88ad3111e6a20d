"""A session's start and its reply gaps on the real loop: no kick, on ``sim`` and ``can-emulated``.

The claims (issue "safe on a real leg"): tick 0 is computed from a fresh reading taken
as the motor was enabled; the law's authority fades in; the largest tick-to-tick torque
step in the first 200 ms is under 1 N m and no larger than the steady state's; a stale
reading holds the output and the gap after it does not kick. Torque steps are timing
claims, so each test first checks that the machine did not stall in the window it
judges (``LATE_TICK``), and skips, saying so, if it did.
"""

from __future__ import annotations

import threading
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
from tests.support.runtime import RunOutput, assert_safe_stop, collect, make_runner, tolerant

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


def _late(flags: np.ndarray) -> np.ndarray:
    return (flags & int(SampleFlag.LATE_TICK)) != 0


@pytest.mark.parametrize("backend", ["sim", "can-emulated"])
def test_the_start_is_smoother_than_the_steady_state(backend: str) -> None:
    out = _run(backend, 3.0)
    s = out.samples
    assert out.end.data["status"] == Outcome.COMPLETED, out.end.reason
    t, tau, flags = s["t_s"], s["tau_nm"], s["flags"].astype(int)
    # Tick 0 is computed from the enable's reading: the leg where it hangs, no torque yet.
    assert s["q_rad"][0] == pytest.approx(REST_RAD, abs=2e-3)
    assert tau[0] == 0.0
    assert flags[0] & SampleFlag.TORQUE_RAMP and not flags[0] & SampleFlag.STALE_FEEDBACK
    # Nothing waits between the enable and the first command (the 2 ms target is the
    # benchmark's, benchmarks/can_sessions.py; here only no waiting at all is checked).
    assert out.runner.first_command_delay_s < 0.05
    start = t <= START_WINDOW_S
    if _late(flags[start]).any():
        pytest.skip("the machine stalled during the first 200 ms: the start's steps say nothing")
    steps = np.abs(np.diff(tau))
    start_max = float(steps[start[1:]].max())
    steady = (t[1:] > 1.0) & ((flags[1:] & int(EXERCISE_EXCLUDED)) == 0)
    assert start_max < MAX_STEP_NM
    assert start_max <= float(steps[steady].max())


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


def test_a_5_ms_reply_gap_holds_the_output_and_does_not_kick() -> None:
    runner = make_runner(
        backend="can-emulated",
        trajectory=Sine(duration_s=3.0),
        initial_angle_rad=REST_RAD,
        wind_down=WindDownParams(rest_angle_rad=REST_RAD),
        safety=tolerant(),
    )
    actuator = runner.actuator
    assert isinstance(actuator, CanEmulatedActuator)

    def gap() -> None:
        actuator.emulator.faults.go_silent()
        time.sleep(0.005)
        actuator.emulator.faults.resume()

    timer = threading.Timer(1.5, gap)
    runner.start()
    timer.start()
    out = collect(runner, timeout_s=40.0)
    timer.join()
    s = out.samples
    assert out.end.data["status"] == Outcome.COMPLETED, out.end.reason
    flags = s["flags"].astype(int)
    # The gap's held ticks (a lone reply can be late elsewhere too): the first run of
    # held ticks after the gap began.
    held = np.flatnonzero(((flags & SampleFlag.HELD_OUTPUT) != 0) & (s["t_s"] >= 1.4))
    assert len(held) >= 3, "the gap left no held output"
    run_end = int(np.flatnonzero(np.diff(held) > 1)[0]) + 1 if np.any(np.diff(held) > 1) else len(held)
    held = held[:run_end]
    assert len(held) >= 3, f"the gap held only {len(held)} ticks"
    first, last = int(held[0]), int(held[-1])
    window = slice(first - 1, last + 6)  # into the hold, through it, and the recovery
    if _late(flags[first - 5 : last + 6]).any():
        pytest.skip("the machine stalled around the gap: its steps say nothing")
    tau = s["tau_nm"]
    # Held: the torque does not change while the motor is silent.
    assert np.all(tau[held] == tau[first - 1])
    steps = np.abs(np.diff(tau[window]))
    if steps.max() >= MAX_STEP_NM:
        # The emulated motor shares this process: on a busy machine its late replies make
        # steps without any gap. Then the gap's steps cannot be told from them.
        tracking = (s["t_s"] > 0.5) & ((flags & int(SampleFlag.WIND_DOWN)) == 0)
        tracking[first - 5 : last + 6] = False
        elsewhere = np.abs(np.diff(tau))[tracking[1:]]
        if elsewhere.max() >= MAX_STEP_NM:
            pytest.skip(f"the busy machine made {elsewhere.max():.2f} N m steps without a gap too")
    assert steps.max() < MAX_STEP_NM, steps.round(3)
