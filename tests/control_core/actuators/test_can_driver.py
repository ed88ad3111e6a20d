"""The ``can`` driver against the emulated AK motor, on python-can's real virtual bus.

No mocks: every test puts frames on a ``virtual`` channel of its own. Fault tests check
each injected fault at the driver, and check every fresh reading against the emulator's
own log of what it answered to which frame, so a late reply taken for the next command
would show.
"""

from __future__ import annotations

import logging
import math
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from control_core.actuators.base import ActuatorInitError, ActuatorReading
from control_core.actuators.can.codec import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    P_BITS,
    SET_ZERO,
    T_BITS,
    float_to_uint,
    pack_command,
    quantum,
    uint_to_float,
    unpack_command,
    unpack_reply,
)
from control_core.actuators.can.driver import AkMitMotor
from control_core.actuators.can.emulated import CanEmulatedActuator
from control_core.actuators.can.emulated import create as create_emulated
from control_core.actuators.can.emulator import AkMotorEmulator
from control_core.actuators.registry import create_actuator, release_actuator
from control_core.actuators.sim import SimulatedLeg
from control_core.plant import PlantParams, static_torque_nm
from control_core.subject import subject_preset

PLANT: PlantParams = subject_preset("A").plant()
PERIOD_S = 0.001
ROOMY_TIMEOUT_S = 0.02
"""Reply timeout for tests that count faults exactly: host noise (other processes on
this 2-core machine) delays a reply past the default 0.8 ms now and then, and under
heavy load past 5 ms."""
Tick = tuple[ActuatorReading, int | None]


def start(actuator: AkMitMotor) -> ActuatorReading:
    """Start and send a first command, so the first ``read()`` has a reply to wait for."""
    reading = actuator.start()
    actuator.write(0.0)
    return reading


def run_ticks(
    actuator: AkMitMotor,
    n: int,
    torque: Callable[[ActuatorReading], float] = lambda _r: 0.0,
) -> list[Tick]:
    """``n`` ticks of read-then-write, paced at 1 kHz; each reading with the seq it answers."""
    ticks: list[Tick] = []
    next_s = time.perf_counter()
    for _ in range(n):
        reading = actuator.read()
        ticks.append((reading, actuator.last_reply_seq if reading.fresh else None))
        actuator.write(torque(reading))
        next_s += PERIOD_S
        delay_s = next_s - time.perf_counter()
        if delay_s > 0:
            time.sleep(delay_s)
        else:
            next_s = time.perf_counter()
    return ticks


def fresh_flags(ticks: list[Tick]) -> list[bool]:
    return [reading.fresh for reading, _ in ticks]


def assert_matched_to_the_right_frame(
    actuator: CanEmulatedActuator, ticks: list[Tick], *, misattributed_allowed: int = 0
) -> None:
    """Every fresh reading is the emulator's answer to the frame the driver names.

    With ``misattributed_allowed``, that many readings may instead be the answer to an
    earlier frame, provided the emulator sent it after the named frame was sent: the
    motor itself answered late, which the driver's docstring allows (the data is still
    newer than the command). Stale data taken as fresh fails either way.
    """
    emulator = actuator.emulator
    misattributed = 0
    for reading, seq in ticks:
        if seq is None:
            continue
        record = emulator.frame_record(seq)
        assert record is not None and record.reply_data is not None, f"frame {seq} got no answer"
        if _answers(actuator, reading, record.reply_data):
            continue
        earlier = (emulator.frame_record(j) for j in range(seq - 1, max(seq - 100, -1), -1))
        match = next(
            (r for r in earlier if r is not None and r.reply_data and _answers(actuator, reading, r.reply_data)),
            None,
        )
        assert match is not None and match.reply_timestamp_s is not None, (
            f"reading taken as the answer to frame {seq} is no answer of the emulator's"
        )
        assert match.reply_timestamp_s >= record.command_timestamp_s - 2e-4, (
            f"reading taken as the answer to frame {seq} is the answer to frame "
            f"{match.frame_index}, sent before frame {seq}: stale data taken as fresh"
        )
        misattributed += 1
    assert misattributed <= misattributed_allowed, f"{misattributed} readings matched to a later frame"


def _answers(actuator: CanEmulatedActuator, reading: ActuatorReading, data: bytes) -> bool:
    """The reading decodes from this reply: velocity and torque as sent, the angle in its cell."""
    if len(data) not in (6, 8):
        return False
    reply = unpack_reply(actuator.ranges, data)
    step = quantum(actuator.ranges.p_min_rad, actuator.ranges.p_max_rad, P_BITS)
    in_cell = reply.position_rad - 1e-12 <= reading.angle_rad <= reply.position_rad + step + 1e-12
    return in_cell and (reading.velocity_rad_s, reading.torque_nm) == (reply.velocity_rad_s, reply.torque_nm)


# -- start, stop, state -----------------------------------------------------------------


def test_start_enters_motor_mode_and_stop_exits(emulated: Callable[..., CanEmulatedActuator]) -> None:
    actuator = emulated(initial_angle_rad=-1.2)
    emulator = actuator.emulator
    assert not emulator.running
    first = actuator.start()
    assert first.fresh
    assert first.angle_rad == pytest.approx(-1.2, abs=0.01)
    assert first.temperature_c == 30.0 and first.error_code == 0
    assert actuator.last_reply_seq == 0
    assert emulator.motor_mode and emulator.running and actuator.active
    assert emulator.reply_for_frame(0) is not None

    actuator.stop()
    assert not actuator.active
    assert actuator.exit_confirmed
    assert not emulator.motor_mode
    assert not emulator.running and emulator.error is None
    assert emulator.frames_received == 3  # enter, zero torque, exit
    assert emulator.applied_torque_nm == 0.0
    actuator.stop()  # twice is fine
    assert actuator.write(3.0) == 3.0  # clamped and recorded, not sent
    assert emulator.frames_received == 3
    assert not actuator.read().fresh


def test_stop_is_safe_when_the_bus_is_already_dead() -> None:
    emulator = AkMotorEmulator(PLANT)
    emulator.start()
    bus = can.Bus(interface="virtual", channel=emulator.channel, ignore_config=True)
    try:
        with AkMitMotor(bus=bus, motor_id=emulator.motor_id) as actuator:
            assert actuator.start().fresh
            bus.shutdown()
            actuator.stop()  # send fails: logged, not raised
            assert not actuator.exit_confirmed
            actuator.stop()
    finally:
        bus.shutdown()
        emulator.stop()


def test_release_from_a_new_connection_disables_a_motor_left_driving(tmp_path: Path) -> None:
    """What the server does when the control process died with the motor in motor mode."""
    emulator = AkMotorEmulator(PLANT, realtime_priority=49)  # as the can-emulated backend asks
    emulator.start()
    dead_bus = can.Bus(interface="virtual", channel=emulator.channel, ignore_config=True)
    try:
        driver = AkMitMotor(bus=dead_bus, motor_id=emulator.motor_id, reply_timeout_s=ROOMY_TIMEOUT_S)
        driver.start()
        driver.write(4.0)
        assert driver.read().fresh
        dead_bus.shutdown()  # the driving process is gone, its last command still applied
        assert emulator.motor_mode and emulator.applied_torque_nm == pytest.approx(4.0, abs=0.01)
        trace = tmp_path / "session.asc"
        trace.write_text("the session's trace\n")
        options = {"interface": "virtual", "channel": emulator.channel, "motor_id": emulator.motor_id}
        released = release_actuator("can", plant=PLANT, period_s=PERIOD_S, trace_path=str(trace), **options)
        assert released is True
        assert not emulator.motor_mode
        assert emulator.applied_torque_nm == 0.0
        assert trace.read_text() == "the session's trace\n"  # left as the session wrote it
    finally:
        dead_bus.shutdown()
        emulator.stop()


def test_release_reports_a_motor_that_does_not_answer() -> None:
    channel = f"nobody-{uuid.uuid4().hex}"
    t0 = time.monotonic()
    assert release_actuator("can", interface="virtual", channel=channel, motor_id=1) is False
    assert time.monotonic() - t0 < 3.0  # 3 attempts of 2 frames, 0.2 s each
    assert release_actuator("can", interface="no-such-interface", channel=channel) is False
    assert release_actuator("sim", plant=PLANT) is None  # nothing outlives the process
    assert release_actuator("can-emulated", plant=PLANT) is None


def test_a_bus_handed_in_is_left_open() -> None:
    emulator = AkMotorEmulator(PLANT)
    emulator.start()
    bus = can.Bus(interface="virtual", channel=emulator.channel, ignore_config=True)
    try:
        actuator = AkMitMotor(bus=bus, motor_id=emulator.motor_id)
        actuator.start()
        actuator.stop()
        assert actuator.exit_confirmed
        bus.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))  # still open
    finally:
        bus.shutdown()
        emulator.stop()


def test_start_without_a_motor_raises_init_error() -> None:
    actuator = AkMitMotor(
        interface="virtual", channel=f"nobody-{uuid.uuid4().hex}", ignore_config=True, init_timeout_s=0.02
    )
    with pytest.raises(ActuatorInitError, match="did not answer"):
        actuator.start()
    assert not actuator.active
    actuator.stop()


def test_start_with_a_bad_interface_raises_init_error() -> None:
    actuator = AkMitMotor(interface="no-such-interface", channel="x", ignore_config=True)
    with pytest.raises(ActuatorInitError, match="cannot open CAN bus"):
        actuator.start()


def test_set_zero(emulated: Callable[..., CanEmulatedActuator]) -> None:
    actuator = emulated(initial_angle_rad=-1.0, plant_clock="command")
    actuator.start()
    assert actuator.set_zero().angle_rad == pytest.approx(0.0, abs=1e-3)


# -- torque clamp and decoding ---------------------------------------------------------


def test_torque_is_clamped_to_the_limit(emulated: Callable[..., CanEmulatedActuator]) -> None:
    actuator = emulated(torque_limit_nm=5.0, plant_clock="command", reply_timeout_s=ROOMY_TIMEOUT_S)
    actuator.start()
    step = quantum(actuator.ranges.t_min_nm, actuator.ranges.t_max_nm, T_BITS)
    for asked, expected in ((100.0, 5.0), (-100.0, -5.0), (math.nan, 0.0), (math.inf, 0.0), (2.5, 2.5)):
        assert actuator.write(asked) == expected
        reading = actuator.read()
        assert reading.fresh
        assert reading.torque_nm == pytest.approx(expected, abs=step)
        assert actuator.emulator.applied_torque_nm == pytest.approx(expected, abs=step)


def test_torque_limit_defaults_and_bounds() -> None:
    assert create_emulated(plant=PLANT).torque_limit_nm == 18.0
    assert create_emulated(plant=PLANT, model="AK60-6").torque_limit_nm == 15.0
    assert create_emulated(plant=PLANT, model="AK70-10").torque_limit_nm == 18.0  # the plant's limit
    with pytest.raises(ValueError, match="exceeds"):
        AkMitMotor(model="AK80-9", torque_limit_nm=20.0)
    with pytest.raises(ValueError, match="unknown motor model"):
        AkMitMotor(model="AK99")


def test_replies_decoded_with_temperature_and_error_code(emulated: Callable[..., CanEmulatedActuator]) -> None:
    actuator = emulated(temperature_c=41.0, reply_timeout_s=ROOMY_TIMEOUT_S)
    start(actuator)
    ticks = run_ticks(actuator, 5)
    assert all(r.temperature_c == 41.0 and r.error_code == 0 for r, _ in ticks)
    actuator.emulator.set_temperature(77.4)
    actuator.emulator.faults.report_error(1)
    ticks = run_ticks(actuator, 5)[2:]
    assert all(r.temperature_c == 77.0 and r.error_code == 1 and r.fresh for r, _ in ticks)
    actuator.emulator.faults.report_error(0)
    assert all(r.error_code == 0 for r, _ in run_ticks(actuator, 5)[2:])
    assert_matched_to_the_right_frame(actuator, ticks)


def test_six_byte_replies_have_no_temperature(cleanup: list[AkMitMotor]) -> None:
    actuator = CanEmulatedActuator(AkMotorEmulator(PLANT, reply_length=6))
    cleanup.append(actuator)
    reading = actuator.start()
    assert reading.fresh and math.isnan(reading.temperature_c) and reading.error_code == 0


# -- faults, injected for real -----------------------------------------------------------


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
    assert fresh_flags(delayed)[2:].count(True) == 0, "a late reply was taken for a newer command"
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


# -- trace files --------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".asc", ".log", ".blf"])
def test_trace_file_readable_with_can_log_reader(
    emulated: Callable[..., CanEmulatedActuator], tmp_path: Path, suffix: str
) -> None:
    path = tmp_path / f"run{suffix}"
    actuator = emulated(trace_path=path, reply_timeout_s=ROOMY_TIMEOUT_S)
    start(actuator)
    run_ticks(actuator, 20)
    actuator.stop()
    sent = actuator.frames_sent
    messages = list(can.LogReader(path))
    tx = [m for m in messages if not m.is_rx]
    rx = [m for m in messages if m.is_rx]
    assert len(tx) == sent
    assert bytes(tx[0].data) == ENTER_MOTOR_MODE and bytes(tx[-1].data) == EXIT_MOTOR_MODE
    assert all(m.arbitration_id == actuator.motor_id and not m.is_extended_id for m in tx)
    assert bytes(tx[1].data) == pack_command(actuator.ranges, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert len(rx) == actuator.replies_ok + actuator.replies_late
    assert len(rx) >= sent - 2
    assert all(m.arbitration_id == 0 and m.data[0] == actuator.motor_id for m in rx)
    assert unpack_reply(actuator.ranges, bytes(rx[0].data)).temperature_c == 30.0


# -- the emulator's firmware -------------------------------------------------------------


def test_emulator_honours_kp_kd_and_modes() -> None:
    emulator = AkMotorEmulator(PLANT, initial_angle_rad=-1.3)
    emulator.start()
    bus = can.Bus(interface="virtual", channel=emulator.channel, ignore_config=True)
    ranges = emulator.ranges

    def exchange(data: bytes, timeout_s: float = 0.5) -> tuple[float, float, float]:
        bus.send(can.Message(arbitration_id=emulator.motor_id, data=data, is_extended_id=False))
        msg = bus.recv(timeout=timeout_s)
        assert msg is not None and msg.arbitration_id == 0
        reply = unpack_reply(ranges, bytes(msg.data))
        return reply.position_rad, reply.velocity_rad_s, reply.torque_nm

    try:
        # Outside motor mode a command applies no torque, but is answered.
        assert exchange(pack_command(ranges, 0.0, 0.0, 0.0, 0.0, 5.0))[2] == pytest.approx(0.0, abs=0.01)
        exchange(ENTER_MOTOR_MODE)
        frame = pack_command(ranges, -1.0, 0.0, 20.0, 1.0, 0.5)
        cmd = unpack_command(ranges, frame)  # the gains as the firmware sees them
        p, v, tau = exchange(frame)
        expected = cmd.kp_nm_rad * (cmd.position_rad - p) + cmd.kd_nm_s_rad * (cmd.velocity_rad_s - v)
        # Quantisation: torque field 0.009, kp * position step 0.008, kd * velocity step 0.024.
        assert tau == pytest.approx(expected + cmd.torque_nm, abs=0.05)
        assert exchange(pack_command(ranges, 12.0, 0.0, 500.0, 0.0, 0.0))[2] == pytest.approx(18.0)
        exchange(EXIT_MOTOR_MODE)
        assert emulator.applied_torque_nm == 0.0 and not emulator.motor_mode
        # Zeroing: silent for about a second (as the AK firmware is), then answering from zero.
        started = time.monotonic()
        assert exchange(SET_ZERO, timeout_s=2.0)[0] == pytest.approx(0.0, abs=1e-3)
        assert time.monotonic() - started >= emulator.zero_silence_s - 0.01
    finally:
        bus.shutdown()
        emulator.stop()
    assert emulator.error is None


def test_command_clock_reproduces_the_sim_backend(emulated: Callable[..., CanEmulatedActuator]) -> None:
    actuator = emulated(plant_clock="command", initial_angle_rad=-1.5, reply_timeout_s=0.1)
    sim = SimulatedLeg(PLANT, period_s=PERIOD_S, initial_angle_rad=-1.5)
    actuator.start()
    sim.start()
    ranges = actuator.ranges
    for k in range(300):
        wanted = 6.0 * math.sin(2 * math.pi * k / 150) + static_torque_nm(PLANT, -1.0)
        actuator.write(wanted)
        assert actuator.read().fresh
        # The motor applies the torque its 12-bit field carries: give sim the same.
        code = float_to_uint(wanted, ranges.t_min_nm, ranges.t_max_nm, T_BITS)
        sim.write(uint_to_float(code, ranges.t_min_nm, ranges.t_max_nm, T_BITS))
    q_emu, v_emu = actuator.emulator.state
    assert q_emu == pytest.approx(sim.state.angle_rad, abs=1e-12)
    assert v_emu == pytest.approx(sim.state.velocity_rad_s, abs=1e-12)
    assert abs(q_emu + 1.5) > 0.05  # it did move


# -- registry and closed loop ------------------------------------------------------------


def test_registry_builds_both_can_backends(cleanup: list[AkMitMotor], caplog: pytest.LogCaptureFixture) -> None:
    emulated_motor = create_actuator(
        "can-emulated", plant=PLANT, period_s=PERIOD_S, initial_angle_rad=-1.1, plant_clock="command"
    )
    assert isinstance(emulated_motor, CanEmulatedActuator)
    cleanup.append(emulated_motor)
    assert emulated_motor.name == "can-emulated"
    emulated_motor.set_wearer_torque(2.5)
    assert emulated_motor.emulator.wearer_torque_nm == 2.5
    with caplog.at_level(logging.WARNING):
        driver = create_actuator(
            "can",
            interface="virtual",
            channel=emulated_motor.emulator.channel,
            ignore_config=True,
            plant=PLANT,
            period_s=PERIOD_S,
            initial_angle_rad=-1.1,
            chanel="typo",
        )
    assert isinstance(driver, AkMitMotor) and driver.name == "can"
    assert driver.torque_limit_nm == 18.0
    assert "chanel" in caplog.text and "period_s" not in caplog.text
    assert emulated_motor.start().angle_rad == pytest.approx(-1.1, abs=1e-3)


def test_closed_loop_pd_hold_through_the_emulator(emulated: Callable[..., CanEmulatedActuator]) -> None:
    actuator = emulated(initial_angle_rad=-1.4)  # default timeout, wall-clock plant
    target_rad = -0.8

    def pd(reading: ActuatorReading) -> float:
        error = target_rad - reading.angle_rad
        return 60.0 * error - 5.0 * reading.velocity_rad_s + static_torque_nm(PLANT, reading.angle_rad)

    start(actuator)
    ticks = run_ticks(actuator, 1000, pd)
    final = ticks[-1][0]
    assert final.angle_rad == pytest.approx(target_rad, abs=0.02)
    assert abs(final.velocity_rad_s) < 0.2
    assert actuator.emulator.state.angle_rad == pytest.approx(target_rad, abs=0.02)
    assert fresh_flags(ticks).count(True) >= 800  # loose: other processes share the 2 cores
    assert_matched_to_the_right_frame(actuator, ticks, misattributed_allowed=10)
