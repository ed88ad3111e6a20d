"""Faults injected in the emulated AK motor, seen at the ``can`` driver.

Each injected fault is checked at the driver, and every fresh reading against the
emulator's own log of what it answered to which frame, so a late reply taken for the
next command would show.

The emulated motor answers on python-can's virtual bus from a thread of its own, in
real time: these tests are in the real-time set (retried once, then failed).
"""

from __future__ import annotations

from collections.abc import Callable

import can
import pytest

from control_core.actuators.can.emulated import CanEmulatedActuator
from tests.support.can_ticks import ROOMY_TIMEOUT_S, assert_matched_to_the_right_frame, fresh_flags, run_ticks, start

PERIOD_S = 0.001

# -- faults, injected for real -----------------------------------------------------------

pytestmark = [pytest.mark.realtime, pytest.mark.flaky(reruns=1)]


def test_dropped_replies_give_exactly_n_stale_reads(emulated: Callable[..., CanEmulatedActuator]) -> None:
    actuator = emulated(reply_timeout_s=ROOMY_TIMEOUT_S)
    start(actuator)
    before = run_ticks(actuator, 10)
    missing_before, late_before = actuator.replies_missing, actuator.replies_late
    actuator.emulator.faults.drop_replies(3)
    ticks = run_ticks(actuator, 20)
    flags = fresh_flags(ticks)
    first_stale = flags.index(False)
    assert flags[first_stale : first_stale + 4] == [False, False, False, True]
    stale = [r for r, _ in ticks[first_stale : first_stale + 3]]
    last_fresh = ticks[first_stale - 1][0] if first_stale else before[-1][0]
    assert all(r.timestamp_s == last_fresh.timestamp_s and r.angle_rad == last_fresh.angle_rad for r in stale)
    # Any other stale read is host noise (a reply later than the timeout), counted as late.
    noise = flags.count(False) - 3
    assert actuator.replies_missing - missing_before == 3 + noise
    assert actuator.replies_late - late_before == noise
    assert noise <= 2
    assert_matched_to_the_right_frame(actuator, before + ticks)


def test_silent_motor_is_stale_until_resume(emulated: Callable[..., CanEmulatedActuator]) -> None:
    actuator = emulated(reply_timeout_s=ROOMY_TIMEOUT_S)
    start(actuator)
    assert all(fresh_flags(run_ticks(actuator, 5)))
    actuator.emulator.faults.go_silent()
    silent = run_ticks(actuator, 15)
    assert not any(fresh_flags(silent)[2:])  # a reply already on its way may still land
    actuator.emulator.faults.resume()
    after = run_ticks(actuator, 20)
    assert all(fresh_flags(after)[2:])
    assert actuator.replies_missing >= 13
    assert_matched_to_the_right_frame(actuator, silent + after)


def test_malformed_replies_are_counted_and_stale(emulated: Callable[..., CanEmulatedActuator]) -> None:
    actuator = emulated(reply_timeout_s=ROOMY_TIMEOUT_S)
    start(actuator)
    run_ticks(actuator, 5)
    actuator.emulator.faults.send_malformed(4)  # 3 bytes, 7 bytes, 0 bytes, a remote frame
    ticks = run_ticks(actuator, 15)
    assert fresh_flags(ticks).count(False) == 4
    assert actuator.malformed_frames == 4
    assert actuator.replies_late == 0
    assert all(fresh_flags(ticks)[-5:])
    assert_matched_to_the_right_frame(actuator, ticks)


def test_frames_of_other_devices_are_ignored(emulated: Callable[..., CanEmulatedActuator]) -> None:
    actuator = emulated(reply_timeout_s=ROOMY_TIMEOUT_S)
    start(actuator)
    other = can.Bus(interface="virtual", channel=actuator.emulator.channel, ignore_config=True)
    try:
        other.send(can.Message(arbitration_id=0, data=b"\x07" + bytes(7), is_extended_id=False))  # motor 7
        other.send(can.Message(arbitration_id=0x123, data=bytes(3), is_extended_id=False))
        other.send(can.Message(arbitration_id=0, data=bytes(8), is_extended_id=True))
        ticks = run_ticks(actuator, 10)
    finally:
        other.shutdown()
    assert all(fresh_flags(ticks))
    assert actuator.malformed_frames == 0 and actuator.replies_late == 0
    assert_matched_to_the_right_frame(actuator, ticks)


def test_error_code_reaches_the_reading(emulated: Callable[..., CanEmulatedActuator]) -> None:
    actuator = emulated(reply_timeout_s=ROOMY_TIMEOUT_S)
    start(actuator)
    actuator.emulator.faults.report_error(5)
    reading = run_ticks(actuator, 4)[-1][0]
    assert reading.fresh and reading.error_code == 5


def test_latency_beyond_the_timeout_is_late_not_the_next_reply(
    emulated: Callable[..., CanEmulatedActuator],
) -> None:
    actuator = emulated(reply_timeout_s=0.002)
    start(actuator)
    run_ticks(actuator, 5)
    actuator.emulator.faults.add_latency(0.010)  # ten ticks: far beyond tick + timeout
    delayed = run_ticks(actuator, 40)
    # A reading fresh despite the latency is only possible where this thread stalled for
    # ten ticks (a busy machine); it must then answer its own frame, not an older one.
    assert_matched_to_the_right_frame(actuator, delayed[2:])
    assert fresh_flags(delayed)[2:].count(False) >= 25
    assert actuator.replies_late >= 25
    actuator.emulator.faults.add_latency(0.0)
    after = run_ticks(actuator, 40)
    assert fresh_flags(after)[-20:].count(True) >= 18
    assert actuator.replies_late >= 35  # the ones still in flight came, late
    assert_matched_to_the_right_frame(actuator, delayed + after)


def test_a_stalled_motor_answers_in_a_burst_matched_in_order(
    emulated: Callable[..., CanEmulatedActuator],
) -> None:
    actuator = emulated(reply_timeout_s=0.004)
    start(actuator)
    run_ticks(actuator, 5)
    late_before = actuator.replies_late
    actuator.emulator.faults.stall(0.030)  # frames queue, then come back answered in one burst
    ticks = run_ticks(actuator, 40)
    assert fresh_flags(ticks).count(False) >= 4
    assert actuator.replies_late - late_before >= 4
    assert fresh_flags(ticks)[-10:].count(True) >= 8
    assert_matched_to_the_right_frame(actuator, ticks, misattributed_allowed=3)
