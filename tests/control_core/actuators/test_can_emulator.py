"""The emulated AK motor's firmware: MIT-mode gains and modes, and its command clock."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import can
import pytest

from control_core.actuators.can.codec import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    SET_ZERO,
    T_BITS,
    float_to_uint,
    pack_command,
    uint_to_float,
    unpack_command,
    unpack_reply,
)
from control_core.actuators.can.emulated import CanEmulatedActuator
from control_core.actuators.can.emulator import AkMotorEmulator
from control_core.actuators.sim import SimulatedLeg
from control_core.plant import PlantParams, static_torque_nm
from control_core.subject import subject_preset

PLANT: PlantParams = subject_preset("A").plant()
PERIOD_S = 0.001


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
