"""The deadline pacer against a fake clock: absolute deadlines, late ticks, no catch-up."""

from __future__ import annotations

import pytest

from control_core.runtime.timing import DeadlinePacer


class FakeClock:
    """A clock that advances only when slept on or told to."""

    def __init__(self) -> None:
        self.now_s = 100.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now_s

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now_s += seconds


def make(period_s: float = 0.001) -> tuple[DeadlinePacer, FakeClock]:
    clock = FakeClock()
    return DeadlinePacer(period_s, spin_s=0.0, clock=clock, sleep=clock.sleep), clock


def test_on_time_ticks_follow_absolute_deadlines() -> None:
    pacer, clock = make()
    pacer.start()
    start = clock.now_s
    for k in range(5):
        lateness = pacer.wait()
        assert lateness == pytest.approx(0.0, abs=1e-12)
        assert clock.now_s == pytest.approx(start + k * 0.001)
        clock.now_s += 0.0003  # the tick's work
    stats = pacer.stats()
    assert stats.ticks == 5
    assert stats.missed_ticks == 0
    assert stats.late_ticks == 0


def test_work_time_does_not_accumulate_drift() -> None:
    pacer, clock = make()
    pacer.start()
    start = clock.now_s
    for _ in range(1000):
        pacer.wait()
        clock.now_s += 0.0004
    pacer.wait()
    assert clock.now_s == pytest.approx(start + 1.0, abs=1e-9)


def test_late_tick_is_counted_and_missed_deadlines_are_skipped_not_caught_up() -> None:
    pacer, clock = make()
    pacer.start()
    start = clock.now_s
    pacer.wait()
    clock.now_s += 0.0035  # a stall of 3.5 periods
    lateness = pacer.wait()
    assert lateness == pytest.approx(0.0025)
    assert pacer.last_missed == 2
    # The next tick waits for the next future deadline (start + 4 ms), no burst.
    before = clock.now_s
    lateness = pacer.wait()
    assert lateness == pytest.approx(0.0)
    assert clock.now_s == pytest.approx(start + 0.004)
    assert clock.now_s > before
    stats = pacer.stats()
    assert stats.missed_ticks == 2
    assert stats.late_ticks == 1
    assert stats.worst_missed_streak == 2
    assert stats.lateness_max_us == pytest.approx(2500.0)


def test_slightly_late_tick_is_late_but_not_missed() -> None:
    pacer, clock = make()
    pacer.start()
    pacer.wait()
    clock.now_s += 0.0016
    lateness = pacer.wait()
    assert lateness == pytest.approx(0.0006)
    assert pacer.last_missed == 0
    assert pacer.stats().late_ticks == 1


def test_percentiles_reflect_lateness() -> None:
    pacer, clock = make()
    pacer.start()
    for k in range(100):
        pacer.wait()
        clock.now_s += 0.0011 if k == 50 else 0.0001
    stats = pacer.stats()
    assert stats.lateness_p50_us == pytest.approx(0.0, abs=1.0)
    assert stats.lateness_p99_us == pytest.approx(0.0, abs=1.0)
    assert stats.lateness_max_us == pytest.approx(100.0)


def test_percentiles_come_from_the_whole_run_to_one_bin() -> None:
    pacer, clock = make()
    pacer.start()
    start = clock.now_s
    lateness_us = [5.0] * 900 + [50.0] * 90 + [400.0] * 10
    pacer.wait()
    for k, late in enumerate(lateness_us, start=1):
        clock.now_s = start + k * 0.001 + late * 1e-6  # tick k starts ``late`` after its deadline
        assert pacer.wait() == pytest.approx(late * 1e-6)
    stats = pacer.stats()
    assert stats.lateness_p50_us == pytest.approx(5.0, abs=1.0)
    assert stats.lateness_p99_us == pytest.approx(50.0, abs=1.0)
    assert stats.lateness_max_us == pytest.approx(400.0)


def test_rejects_bad_period() -> None:
    with pytest.raises(ValueError, match="period_s"):
        DeadlinePacer(0.0)
