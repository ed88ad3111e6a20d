"""The ``can`` driver against the emulated AK motor, on python-can's real virtual bus: start,
stop and release, torque clamp and decoding, trace files, the registry and a closed loop.

No mocks: every test puts frames on a ``virtual`` channel of its own.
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
    T_BITS,
    pack_command,
    quantum,
    unpack_reply,
)
from control_core.actuators.can.driver import AkMitMotor
from control_core.actuators.can.emulated import CanEmulatedActuator
from control_core.actuators.can.emulated import create as create_emulated
from control_core.actuators.can.emulator import AkMotorEmulator
from control_core.actuators.registry import create_actuator, release_actuator
from control_core.plant import PlantParams, static_torque_nm
from control_core.subject import subject_preset
from tests.support.can_ticks import ROOMY_TIMEOUT_S, assert_matched_to_the_right_frame, fresh_flags, run_ticks, start

PLANT: PlantParams = subject_preset("A").plant()
PERIOD_S = 0.001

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
