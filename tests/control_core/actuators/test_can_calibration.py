"""The device profile between motor and joint: mount direction, offset, drive scale, zero, firmware table.

The emulated motor is mounted as a real one is (its own direction, offset and drive); a
driver whose profile matches reads and drives the joint's own units, one whose profile
does not, visibly does not. Then the trace: frames in timestamp order, late ones too.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np
import pytest

from control_core.actuators.can.backend import create as create_can
from control_core.actuators.can.emulated import CanEmulatedActuator
from control_core.plant import static_torque_nm
from tests.control_core.actuators.conftest import PLANT

MOUNT = {"mount_direction": -1, "mount_offset_rad": 0.3, "emulated_torque_scale": 0.75}
PROFILE = {"direction": -1, "angle_offset_rad": 0.3, "torque_scale": 0.75}


def settle_readings(actuator: CanEmulatedActuator, torque_nm: float, ticks: int) -> list[float]:
    """Command ``torque_nm`` for ``ticks`` ticks; the angles read."""
    angles = []
    for _ in range(ticks):
        actuator.write(torque_nm)
        time.sleep(0.001)
        reading = actuator.read()
        if reading.fresh:
            angles.append(reading.angle_rad)
    return angles


def test_a_matching_profile_reads_and_drives_the_joint(emulated: Callable[..., CanEmulatedActuator]) -> None:
    act = emulated(initial_angle_rad=-1.2, reply_timeout_s=0.02, **MOUNT, **PROFILE)
    assert act.torque_limit_nm == pytest.approx(0.75 * 18.0)  # the drive's capacity at the joint
    # Someone holds the leg at the pose until it is read: unheld, it fell on the wall clock
    # before the first reading (1.1 mrad once on a busy machine).
    hold = static_torque_nm(PLANT, -1.2)
    act.set_wearer_torque(hold)
    first = act.start()
    assert first.angle_rad == pytest.approx(-1.2, abs=1e-3)
    act.set_wearer_torque(0.0)  # let go: the motor holds it
    angles = settle_readings(act, hold, 200)
    # The joint torque asked for is the one the emulated joint gets (through the mirrored drive).
    assert act.emulator.applied_torque_nm == pytest.approx(hold, abs=0.02)
    assert np.max(np.abs(np.array(angles) - act.emulator.state.angle_rad)) < 0.02
    assert angles[-1] == pytest.approx(act.emulator.state.angle_rad, abs=1e-3)


def test_a_profile_with_the_wrong_direction_reads_a_mirrored_leg(
    emulated: Callable[..., CanEmulatedActuator],
) -> None:
    act = emulated(initial_angle_rad=-1.2, reply_timeout_s=0.02, **MOUNT, **{**PROFILE, "direction": 1})
    act.set_wearer_torque(static_torque_nm(PLANT, -1.2))  # held at the pose, as above
    reading = act.start()
    # The motor reads -(q - 0.3) = 1.5; read with +1: 1.5 + 0.3 = 1.8 instead of -1.2.
    assert reading.angle_rad == pytest.approx(1.8, abs=1e-3)


def test_zeroing_at_a_known_pose_makes_that_pose_the_offset(emulated: Callable[..., CanEmulatedActuator]) -> None:
    act = emulated(initial_angle_rad=-1.4, reply_timeout_s=0.02, **MOUNT, **{**PROFILE, "angle_offset_rad": 0.0})
    act.set_wearer_torque(static_torque_nm(PLANT, -1.4))  # someone holds the leg at the pose
    assert act.start().angle_rad != pytest.approx(-1.4, abs=0.05)  # the profile's offset is wrong
    started = time.monotonic()
    zeroed = act.set_zero(pose_rad=-1.4)  # the leg is held at -1.4 rad
    assert time.monotonic() - started >= act.emulator.zero_silence_s - 0.01  # it waited out the silence
    assert act.angle_offset_rad == -1.4
    assert zeroed.angle_rad == pytest.approx(-1.4, abs=2e-3)
    assert act.emulator.state.angle_rad == pytest.approx(-1.4, abs=2e-3)
    act.set_wearer_torque(0.0)  # let go: the leg moves, and is read in joint units
    angles = settle_readings(act, static_torque_nm(PLANT, -1.3), 300)
    assert abs(angles[-1] + 1.4) > 0.02
    assert angles[-1] == pytest.approx(act.emulator.state.angle_rad, abs=2e-3)


def test_the_firmware_table_must_match_the_motors(emulated: Callable[..., CanEmulatedActuator]) -> None:
    right = emulated(initial_angle_rad=-1.2, firmware="V1.1", reply_timeout_s=0.02)
    wrong = emulated(initial_angle_rad=-1.2, firmware="current", emulated_firmware="V1.1", reply_timeout_s=0.02)
    for act in (right, wrong):
        act.start()
        act.write(-6.0)  # the leg falls: a speed to read
    time.sleep(0.05)
    speeds = {}
    for name, act in (("right", right), ("wrong", wrong)):
        act.write(-6.0)
        time.sleep(0.001)
        reading = act.read()
        assert reading.fresh
        speeds[name] = (reading.velocity_rad_s, act.emulator.state.velocity_rad_s)
    assert speeds["right"][0] == pytest.approx(speeds["right"][1], abs=0.05)
    # Read with today's +-50 rad/s table, a V1.1 (+-22.5) reply is 50 / 22.5 times too fast.
    assert speeds["wrong"][0] == pytest.approx(speeds["wrong"][1] * 50.0 / 22.5, rel=0.05, abs=0.1)


def test_the_can_backend_caps_the_torque_at_the_motors_capacity() -> None:
    driver = create_can(interface="virtual", channel="unused", ignore_config=True, model="AK60-6", plant=PLANT)
    assert driver.torque_limit_nm == 15.0  # the subject's 18 N m is more than the AK60-6 has
    scaled = create_can(interface="virtual", channel="unused", model="AK80-9", torque_scale=0.5, torque_limit_nm=12)
    assert scaled.torque_limit_nm == 9.0


def test_bitrate_is_left_to_python_cans_configuration_unless_given() -> None:
    plain = create_can(interface="virtual", channel="x", plant=PLANT)
    assert "bitrate" not in plain.link._bus_kwargs
    given = create_can(interface="virtual", channel="x", plant=PLANT, bitrate=500_000, bus_options={"fd": False})
    assert given.link._bus_kwargs == {"bitrate": 500_000, "fd": False}


def test_extra_bus_options_reach_the_bus(emulated: Callable[..., CanEmulatedActuator]) -> None:
    emu = emulated(initial_angle_rad=-1.2)
    driver = create_can(
        interface="virtual",
        channel=emu.emulator.channel,
        ignore_config=True,
        plant=PLANT,
        bus_options={"receive_own_messages": True},
    )
    driver.link.open()
    try:
        assert driver.link._bus is not None and driver.link._bus.receive_own_messages is True  # type: ignore[attr-defined]
    finally:
        driver.link.close()


def test_the_trace_is_in_timestamp_order_with_late_replies(
    emulated: Callable[..., CanEmulatedActuator], tmp_path: Path
) -> None:
    trace = tmp_path / "session.asc"
    act = emulated(initial_angle_rad=-1.2, trace_path=trace)
    act.start()
    act.emulator.faults.add_latency(0.003)  # replies reach the bus three ticks late, and are read late
    for _ in range(100):
        act.write(0.0)
        time.sleep(0.001)
        act.read()
    act.stop()
    frames = list(can.LogReader(trace))
    assert len(frames) > 150
    stamps = [f.timestamp for f in frames]
    assert stamps == sorted(stamps)
    assert any(not f.is_rx for f in frames) and any(f.is_rx for f in frames)
    assert not math.isnan(stamps[0])
