"""The sample clock: samples put back on the loop's schedule (see ``control_core.runtime.sample_clock``)."""

from __future__ import annotations

import pytest

from control_core.actuators.base import ActuatorReading
from control_core.runtime.sample_clock import MAX_SAMPLE_INTERVAL_PERIODS, SampleClock

T = 0.001


def _reading(sample_time_s: float, *, angle_rad: float = 0.0, velocity_rad_s: float = 0.0) -> ActuatorReading:
    return ActuatorReading(angle_rad, velocity_rad_s, 0.0, 0.0, sample_time_s=sample_time_s)


def _tick(clock: SampleClock, tick: int, skipped: int, reading: ActuatorReading) -> tuple[float, int]:
    clock.begin_tick(tick, skipped)
    t = clock.observe(tick, reading)
    return t, clock.periods_since_last()


def test_a_plant_clock_is_the_tick() -> None:
    clock = SampleClock(T, wall_clock=False)
    for tick in range(5):
        t, periods = _tick(clock, tick, 3, _reading(tick * T + 0.0004))
        assert t == tick * T and periods == 1 and clock.lateness_s == 0.0


def test_late_samples_are_moved_back_along_the_velocity() -> None:
    clock = SampleClock(T, wall_clock=True)
    sent = 100.0  # the wall clock's origin is arbitrary
    _tick(clock, 0, 0, _reading(sent - 0.003))  # the enable's reading: not counted
    jitter = [0.0001, 0.0, 0.0003, 0.00005, 0.0007]
    for tick, late in enumerate(jitter, start=1):
        # The reading of tick k answers the command sent at tick k-1.
        sample = sent + (tick - 1) * T + late
        t, periods = _tick(clock, tick, 0, _reading(sample, angle_rad=1.0, velocity_rad_s=2.0))
        assert t == pytest.approx(tick * T)
        assert periods == 1
        expected = late - min(jitter[:tick])
        assert clock.lateness_s == pytest.approx(expected, abs=1e-9 + 0.002 * T * tick)
        angle = clock.on_schedule_rad(_reading(sample, angle_rad=1.0, velocity_rad_s=2.0))
        assert angle == pytest.approx(1.0 - 2.0 * clock.lateness_s)


def test_a_skipped_deadline_moves_the_session_time_and_leaves_a_gap_to_fill() -> None:
    clock = SampleClock(T, wall_clock=True)
    _tick(clock, 0, 0, _reading(-0.002))
    for tick in range(1, 4):
        _tick(clock, tick, 0, _reading((tick - 1) * T))
    # Tick 4 wakes 3 deadlines late: its own sample (tick 3's command) is on time.
    t, periods = _tick(clock, 4, 3, _reading(3 * T))
    assert t == pytest.approx(4 * T) and periods == 1
    # Tick 5 reads the answer to tick 4's command, sent at slot 7.
    t, periods = _tick(clock, 5, 3, _reading(7 * T + 0.0001))
    assert t == pytest.approx(8 * T)
    assert periods == 4
    assert clock.lateness_s == pytest.approx(0.0001, abs=1e-5)


def test_a_stall_between_a_deadline_and_its_command_puts_the_sample_in_a_later_slot() -> None:
    clock = SampleClock(T, wall_clock=True)
    _tick(clock, 0, 0, _reading(-0.002))
    for tick in range(1, 4):
        _tick(clock, tick, 0, _reading((tick - 1) * T))
    # Tick 3 was on time but sent its command 6.3 ms late; tick 4 then woke 6 deadlines late.
    t, periods = _tick(clock, 4, 6, _reading(3 * T + 0.0063))
    assert t == pytest.approx(10 * T)
    assert periods == 7
    assert clock.lateness_s == pytest.approx(0.0003, abs=1e-5)


def test_stale_readings_keep_the_last_lateness_and_the_gap_is_counted() -> None:
    clock = SampleClock(T, wall_clock=True)
    _tick(clock, 0, 0, _reading(-0.002))
    _tick(clock, 1, 0, _reading(0.0))
    _tick(clock, 2, 0, _reading(T + 0.0002))
    for tick in (3, 4, 5):
        clock.begin_tick(tick, 0)
        clock.observe(tick, ActuatorReading(0.0, 0.0, 0.0, 0.0, fresh=False, sample_time_s=T))
        assert clock.lateness_s == pytest.approx(0.0002, abs=1e-5)
    _, periods = _tick(clock, 6, 0, _reading(5 * T))
    assert periods == 4  # slots 2, 3 and 4 were not seen


def test_a_gap_is_bounded() -> None:
    clock = SampleClock(T, wall_clock=False)
    _tick(clock, 0, 0, _reading(0.0))
    _, periods = _tick(clock, 500, 0, _reading(0.5))
    assert periods == MAX_SAMPLE_INTERVAL_PERIODS
