"""Ticks of the CAN driver against the emulated motor, and the check that each reading answers the frame it names."""

from __future__ import annotations

import time
from collections.abc import Callable

from control_core.actuators.base import ActuatorReading
from control_core.actuators.can.codec import (
    P_BITS,
    quantum,
    unpack_reply,
)
from control_core.actuators.can.driver import AkMitMotor
from control_core.actuators.can.emulated import CanEmulatedActuator
from control_core.plant import PlantParams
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
        if answers_reply(actuator, reading, record.reply_data):
            continue
        earlier = (emulator.frame_record(j) for j in range(seq - 1, max(seq - 100, -1), -1))
        match = next(
            (r for r in earlier if r is not None and r.reply_data and answers_reply(actuator, reading, r.reply_data)),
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


def answers_reply(actuator: CanEmulatedActuator, reading: ActuatorReading, data: bytes) -> bool:
    """The reading decodes from this reply: velocity and torque as sent, the angle in its cell."""
    if len(data) not in (6, 8):
        return False
    reply = unpack_reply(actuator.ranges, data)
    step = quantum(actuator.ranges.p_min_rad, actuator.ranges.p_max_rad, P_BITS)
    in_cell = reply.position_rad - 1e-12 <= reading.angle_rad <= reply.position_rad + step + 1e-12
    return in_cell and (reading.velocity_rad_s, reading.torque_nm) == (reply.velocity_rad_s, reply.torque_nm)
