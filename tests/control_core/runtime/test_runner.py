"""The real control loop on the simulated leg: tracking, commands and injected faults.

Each fault is injected for real (a NaN reaching the plant, a wearer pushing the leg out
of its range, a stalled tick, an e-stop) and must end in the supervisor's safe stop:
torque ramped to damping and then to zero within ``SafetyLimits.safe_stop_duration_s``
of the trip, torque never above the limit, the reason recorded in the END event.

The loop's logic runs on virtual time (``tests.support.virtual_loop``): a command, a
stall or a fault lands at an exact tick and the outcome is the same in every run. The
few tests of what only the wall clock shows (the loop's rate in real time, an e-stop's
latency) are marked ``realtime``.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from control_core.contract import EXERCISE_EXCLUDED, EventKind, Outcome, SampleFlag
from control_core.plant import resting_angle_rad
from control_core.runtime.runner import StartRefusedError
from control_core.runtime.timebase import VirtualTime
from control_core.safety import SafetyLimits
from control_core.subject import subject_preset
from control_core.trajectories import Hold, Sine
from control_core.wearer import EmgBurst, WearerParams
from tests.support.runtime import SLACK_TICKS, assert_safe_stop, assert_wound_down, collect, make_runner
from tests.support.virtual_loop import FaultScript, run_virtual, runner_for, virtual_runner

TORQUE_LIMIT_NM = 18.0


@pytest.mark.realtime
@pytest.mark.flaky(reruns=1)
def test_tracks_a_sine_in_real_time_and_completes() -> None:
    runner = make_runner(trajectory=Sine(duration_s=3.0))
    t0 = time.monotonic()
    runner.start()
    out = collect(runner)
    wall = time.monotonic() - t0
    s = out.samples
    assert out.end.data["status"] == Outcome.COMPLETED, out.end.reason
    assert 3.0 <= wall < 6.0
    after_fade = s["t_s"] >= 1.0
    window = after_fade & ((s["flags"].astype(int) & EXERCISE_EXCLUDED) == 0)
    rmse = float(np.sqrt(np.mean((s["q_des_rad"][window] - s["q_rad"][window]) ** 2)))
    assert rmse < 0.05
    ticks = s["tick"].astype(int)
    assert np.array_equal(ticks, np.arange(len(ticks)))
    assert out.events[0].kind == EventKind.START
    timing = out.end.data["timing"]
    assert timing["ticks"] == len(ticks)
    assert 900 < timing["achieved_rate_hz"] < 1100


def test_fade_in_starts_from_the_measured_angle() -> None:
    runner = virtual_runner(trajectory=Sine(duration_s=1.5), initial_angle_rad=-1.2)
    runner.start()
    out = collect(runner)
    s = out.samples
    assert s["q_des_rad"][0] == pytest.approx(-1.2, abs=1e-3)
    assert np.max(np.abs(np.diff(s["q_des_rad"]))) < 0.01


def test_start_refused_outside_range_of_motion() -> None:
    runner = make_runner(initial_angle_rad=0.3)
    with pytest.raises(StartRefusedError, match="outside the range of motion"):
        runner.start()
    assert not runner.actuator.active
    assert runner.state == "idle" and runner.finished.is_set()


def test_operator_stop_ends_as_stopped_through_the_wind_down() -> None:
    # The leg starts hanging relaxed, where the wind-down brings it back before the release.
    rest = resting_angle_rad(subject_preset("A").plant())
    clock = VirtualTime()
    runner = virtual_runner(trajectory=Hold(angle_rad=-0.6, duration_s=30.0), initial_angle_rad=rest, time=clock)
    clock.at(1.2, lambda: runner.stop("therapist pressed stop"))
    runner.start()
    out = collect(runner)
    assert out.events_of(EventKind.STOP)[0].tick == 1200
    assert out.end.data["status"] == Outcome.STOPPED
    assert [e.kind for e in out.events].count(EventKind.WIND_DOWN) == 1
    assert_wound_down(out, "therapist pressed stop", rest_rad=rest, speed_bound_rad_s=0.1)


def test_estop_acts_at_the_next_tick_and_ends_within_the_short_safe_stop() -> None:
    clock = VirtualTime()
    runner = virtual_runner(trajectory=Hold(angle_rad=-0.5, duration_s=30.0), time=clock)
    clock.at(1.2, lambda: runner.estop())
    runner.start()
    out = collect(runner)
    assert out.end.data["status"] == Outcome.ESTOPPED
    (estop,) = out.events_of(EventKind.ESTOP)
    assert estop.tick == 1200
    limits = runner.config.safety
    assert out.end.tick - estop.tick <= round(limits.safe_stop_duration_s(estop=True) / 0.001) + 1
    assert_safe_stop(out, "e-stop", trip_tick=1200)


@pytest.mark.realtime
@pytest.mark.flaky(reruns=1)
def test_estop_acts_at_the_next_tick_and_ends_quickly() -> None:
    runner = make_runner(trajectory=Hold(angle_rad=-0.5, duration_s=30.0))
    runner.start()
    time.sleep(1.2)
    tick_before = runner.snapshot()["tick"]
    t_request = time.monotonic()
    runner.estop()
    assert runner.finished.wait(1.0)
    elapsed = time.monotonic() - t_request
    out = collect(runner)
    assert out.end.data["status"] == Outcome.ESTOPPED
    estops = out.events_of(EventKind.ESTOP)
    assert len(estops) == 1
    assert estops[0].tick <= tick_before + 2
    assert elapsed < 0.05 + SLACK_TICKS * 0.001
    assert_safe_stop(out, "e-stop")


def test_estop_is_idempotent() -> None:
    clock = VirtualTime()
    runner = virtual_runner(trajectory=Hold(angle_rad=-0.5, duration_s=30.0), time=clock)
    for k in range(5):
        clock.at(0.3 + 0.0004 * k, lambda: runner.estop())
    runner.start()
    out = collect(runner)
    assert len(out.events_of(EventKind.ESTOP)) == 1


def test_forced_nan_in_the_plant_trips_on_the_tick_it_appears() -> None:
    clock = VirtualTime()
    runner = virtual_runner(trajectory=Hold(angle_rad=-0.8, duration_s=30.0), time=clock)
    clock.at(1.1, lambda: runner.actuator.set_wearer_torque(math.nan))  # the leg's state becomes NaN
    runner.start()
    out = collect(runner)
    s = out.samples
    first_nan = int(np.flatnonzero(~np.isfinite(s["q_rad"]))[0])
    assert_safe_stop(out, "non-finite", trip_tick=first_nan)
    assert out.end.data["status"] == Outcome.FAULTED


def test_wearer_pushing_the_leg_past_its_range_trips_the_range_check() -> None:
    push = WearerParams(
        bursts=(EmgBurst(centre_s=2.0, width_s=2.0, amplitude_mv=0.05),), emg_max_mv=0.05, max_torque_nm=45.0
    )
    safety = SafetyLimits(tracking_error_limit_rad=3.0, velocity_limit_rad_s=30.0)
    runner = virtual_runner(
        trajectory=Hold(angle_rad=-0.2, duration_s=30.0), safety=safety, wearer=push, initial_angle_rad=-0.3
    )
    runner.start()
    out = collect(runner)
    s = out.samples
    beyond = np.flatnonzero(s["q_rad"] > safety.rom_max_rad + safety.rom_margin_rad)
    assert len(beyond) > 0
    assert_safe_stop(out, "left the range of motion", trip_tick=int(beyond[0]))


def test_tracking_error_limit_trips() -> None:
    safety = SafetyLimits(tracking_error_limit_rad=0.1)
    runner = virtual_runner(
        trajectory=Sine(amplitude_rad=0.6, duration_s=10.0), safety=safety, controller="psmc", fade_in_s=0.1
    )
    runner.start()
    out = collect(runner)
    assert_safe_stop(out, "tracking error")


# Held up for 5.5 ms in tick 1100 (after its deadline): tick 1101 starts 4.5 ms after its
# own deadline, so 4 deadlines are skipped.
@pytest.mark.parametrize(("stall_s", "missed"), [(0.0055, 4), (0.0095, 8)])
def test_a_short_stall_is_ridden_through(stall_s: float, missed: int) -> None:
    out = run_virtual(trajectory=Hold(angle_rad=-0.8, duration_s=3.0), script=FaultScript(stalls={1100: stall_s}))
    assert out.end.data["status"] == Outcome.COMPLETED, out.end.reason
    s = out.samples
    late = np.flatnonzero(s["flags"].astype(int) & SampleFlag.LATE_TICK)
    assert late.tolist() == [1101]
    # The session time follows the schedule: the skipped deadlines are a jump in t.
    assert s["t_s"][1101] - s["t_s"][1100] == pytest.approx((missed + 1) * 0.001, abs=1e-4)
    assert out.end.data["timing"]["worst_missed_streak"] == missed


def test_a_stall_beyond_what_the_leg_allows_trips_in_words() -> None:
    # 100 ms held up in tick 1100: beyond the longest stall ridden through (50 ms).
    out = run_virtual(trajectory=Hold(angle_rad=-0.8, duration_s=30.0), script=FaultScript(stalls={1100: 0.1}))
    late = np.flatnonzero(out.samples["flags"].astype(int) & SampleFlag.LATE_TICK)
    assert late.tolist() == [1101]
    assert_safe_stop(out, "the computer was too busy", trip_tick=1100)
    assert out.end.data["timing"]["worst_missed_streak"] >= 99


def test_stale_feedback_trips_after_the_timeout() -> None:
    safety = SafetyLimits(feedback_timeout_s=0.02)
    out = run_virtual(
        trajectory=Hold(angle_rad=-0.8, duration_s=30.0), safety=safety, script=FaultScript(silent={1100: 10_000})
    )
    stale = np.flatnonzero(out.samples["flags"].astype(int) & SampleFlag.STALE_FEEDBACK)
    assert int(stale[0]) == 1100
    assert_safe_stop(out, "feedback stale", trip_tick=1100 + 21)
    first_stop = int(np.flatnonzero(out.samples["flags"].astype(int) & SampleFlag.SAFE_STOP)[0])
    assert first_stop >= 1100 + 19


def test_torque_never_exceeds_the_limit_even_with_huge_gains() -> None:
    from dataclasses import replace

    from control_core.controllers import GainLimits, controller_preset
    from control_core.runtime.runner import RunConfig

    params = replace(
        controller_preset("pid"), kp=1e6, kd=1e3, torque_limit_nm=1e9, gain_limits=GainLimits(kp_max=1e7, kd_max=1e4)
    )
    config = RunConfig(controller=params, trajectory=Sine(duration_s=1.0), safety=SafetyLimits(velocity_limit_rad_s=30))
    runner = runner_for(config, subject_preset("A").plant(), initial_angle_rad=-0.8, torque_limit_nm=12.0)
    runner.start()
    out = collect(runner)
    assert np.max(np.abs(out.samples["tau_nm"])) <= 12.0 + 1e-9


def test_full_sample_queue_is_counted_not_waited_on() -> None:
    runner = virtual_runner(trajectory=Sine(duration_s=1.0), sample_queue_size=100)
    runner.start()
    assert runner.join(30.0)
    out = collect(runner)
    assert runner.dropped_samples > 500
    assert out.end.data["dropped_samples"] == runner.dropped_samples
    assert len(out.events_of(EventKind.QUEUE_OVERFLOW)) >= 1


def test_new_limits_take_effect_and_are_recorded() -> None:
    from control_core.controllers import GainLimits

    clock = VirtualTime()
    runner = virtual_runner(trajectory=Sine(duration_s=30.0), time=clock)
    given: list[float] = []
    snaps: list[dict[str, object]] = []

    def change() -> None:
        runner.update_gain_limits(GainLimits(kp_min=50, kp_max=310))
        runner.update_safety_limits(SafetyLimits(tracking_error_limit_rad=0.7))
        # The limits last given, before the loop has taken them: a second change in the
        # same tick merges onto this one, not onto the limits it replaces.
        given.append(runner.safety_limits.tracking_error_limit_rad)

    def look_and_stop() -> None:
        snaps.append(runner.snapshot())
        runner.stop()

    clock.at(1.2, change)
    clock.at(1.7, look_and_stop)
    runner.start()
    out = collect(runner)
    assert given == [0.7]
    snap = snaps[0]
    changed = out.events_of(EventKind.LIMITS_CHANGED)
    assert len(changed) == 2
    assert float(snap["kp"]) <= 310 + 1e-9  # type: ignore[arg-type]
    assert runner.supervisor.limits.tracking_error_limit_rad == 0.7


def test_runner_can_be_started_from_a_non_main_thread() -> None:
    runner = make_runner(trajectory=Sine(duration_s=0.5))
    errors: list[BaseException] = []

    def go() -> None:
        try:
            runner.start()
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    th = threading.Thread(target=go)
    th.start()
    th.join()
    assert not errors
    out = collect(runner)
    assert out.end.data["status"] == Outcome.COMPLETED
