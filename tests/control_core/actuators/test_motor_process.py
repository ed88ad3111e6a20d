"""The emulated motor in a process of its own: the socket bus between two processes, the
driver's loop against it, faults sent across, and a motor that dies with its host.

Real processes and real Unix sockets throughout; the only emulated part is the motor.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable

import can
import pytest

from control_core.actuators.base import ActuatorOperationError, ActuatorReading
from control_core.actuators.can.emulated import CanMotorProcessActuator
from control_core.actuators.can.motor_process import MotorProcess
from control_core.actuators.can.socket_bus import FRAME, SocketBus, packet_pair
from control_core.plant import static_torque_nm
from tests.support import REPO_ROOT
from tests.support.can_ticks import PLANT, ROOMY_TIMEOUT_S, fresh_flags, run_ticks, start

# -- the socket bus ----------------------------------------------------------------------


def _buses() -> tuple[SocketBus, SocketBus]:
    here, there = packet_pair()
    return SocketBus(here, channel="a"), SocketBus(there, channel="b")


def test_every_kind_of_frame_crosses_the_socket_bus_whole_with_its_timestamp() -> None:
    a, b = _buses()
    try:
        frames = [
            can.Message(arbitration_id=1, data=bytes(range(8)), is_extended_id=False, timestamp=1234.5),
            can.Message(arbitration_id=0x1ABCDEF0, data=b"\x01\x02", is_extended_id=True, timestamp=1.25),
            can.Message(arbitration_id=0, data=b"\x00\x01\x02", is_extended_id=False, timestamp=2.0),  # cut short
            can.Message(arbitration_id=0, is_remote_frame=True, dlc=8, is_extended_id=False, timestamp=3.0),
            can.Message(arbitration_id=0, is_error_frame=True, is_extended_id=False, timestamp=4.0),
        ]
        for msg in frames:
            a.send(msg, timeout=0.1)
        got = [b.recv(timeout=1.0) for _ in frames]
        assert b.recv(timeout=0.0) is None
        for sent, received in zip(frames, got, strict=True):
            assert received is not None
            assert received.equals(sent, timestamp_delta=0.0, check_direction=False, check_channel=False)
            assert received.is_rx and received.channel == "b"
        before = time.time()
        a.send(can.Message(arbitration_id=2, data=b"\x07", is_extended_id=False, timestamp=0.0))
        stamped = b.recv(timeout=1.0)
        assert stamped is not None and before <= stamped.timestamp <= time.time()  # stamped as sent
    finally:
        a.shutdown()
        b.shutdown()


def test_the_other_end_closing_is_an_error_not_silence() -> None:
    a, b = _buses()
    b.shutdown()
    with pytest.raises(can.CanOperationError, match="other end of the bus closed"):
        a.recv(timeout=0.1)
    with pytest.raises(can.CanOperationError, match="other end of the bus closed"):
        a.send(can.Message(arbitration_id=1, data=b"\x00"), timeout=0.1)
    a.shutdown()


def test_a_packet_that_is_not_a_frame_is_refused() -> None:
    here, there = packet_pair()
    bus = SocketBus(here)
    try:
        there.send(b"\x00" * (FRAME.size - 1))
        with pytest.raises(can.CanOperationError, match="not a frame"):
            bus.recv(timeout=1.0)
    finally:
        bus.shutdown()
        there.close()


def test_a_send_the_other_end_never_reads_times_out() -> None:
    a, b = _buses()
    try:
        with pytest.raises(can.CanOperationError, match="timed out"):
            for _ in range(100_000):  # far more than a socket buffer holds
                a.send(can.Message(arbitration_id=1, data=b"\x00" * 8), timeout=0.05)
    finally:
        a.shutdown()
        b.shutdown()


# -- the driver against a motor in its own process -----------------------------------------


def test_the_driver_runs_a_closed_loop_against_a_motor_in_its_own_process(
    in_own_process: Callable[..., CanMotorProcessActuator],
) -> None:
    actuator = in_own_process(initial_angle_rad=-1.2, reply_timeout_s=ROOMY_TIMEOUT_S)
    motor = actuator.emulator
    assert not motor.running
    # Set before the start: the child applies it before its motor runs, so the leg hangs
    # still at its starting angle under the wearer's hold.
    actuator.set_wearer_torque(static_torque_nm(PLANT, -1.2))
    first = start(actuator)
    assert motor.running and motor.pid != os.getpid()
    assert first.fresh and first.angle_rad == pytest.approx(-1.2, abs=0.005)
    target_rad = -0.9

    def pd(reading: ActuatorReading) -> float:
        error = target_rad - reading.angle_rad
        return 60.0 * error - 5.0 * reading.velocity_rad_s + static_torque_nm(PLANT, reading.angle_rad)

    actuator.set_wearer_torque(0.0)
    ticks = run_ticks(actuator, 1500, pd)
    assert fresh_flags(ticks).count(True) >= 1400
    assert ticks[-1][0].angle_rad == pytest.approx(target_rad, abs=0.02)
    assert abs(ticks[-1][0].velocity_rad_s) < 0.2
    actuator.stop()
    assert actuator.exit_confirmed and not motor.running
    assert motor.counters["frames_received"] == actuator.link.frames_sent  # every frame crossed, none twice
    assert motor.counters["error"] is None


def test_faults_reach_the_motor_in_its_own_process(in_own_process: Callable[..., CanMotorProcessActuator]) -> None:
    actuator = in_own_process(reply_timeout_s=ROOMY_TIMEOUT_S)
    start(actuator)
    assert all(fresh_flags(run_ticks(actuator, 50)))
    actuator.emulator.faults.go_silent()
    time.sleep(0.05)  # the message crosses; nothing to wait on but the clock
    assert not any(fresh_flags(run_ticks(actuator, 20)[-10:]))
    actuator.emulator.faults.resume()
    time.sleep(0.05)
    assert all(fresh_flags(run_ticks(actuator, 30)[-10:]))
    actuator.emulator.faults.report_error(3)
    time.sleep(0.05)
    assert run_ticks(actuator, 5)[-1][0].error_code == 3
    with pytest.raises(AttributeError, match="takes only"):
        actuator.emulator.faults.take_drop()


def test_a_motor_process_that_dies_is_a_failed_read_not_a_quiet_leg(
    in_own_process: Callable[..., CanMotorProcessActuator],
) -> None:
    actuator = in_own_process(reply_timeout_s=ROOMY_TIMEOUT_S)
    start(actuator)
    run_ticks(actuator, 20)
    pid = actuator.emulator.pid
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    with pytest.raises(ActuatorOperationError, match="other end of the bus closed"):
        for _ in range(1000):
            actuator.read()
            actuator.write(0.0)
            time.sleep(0.001)
    actuator.stop()  # logged, not raised


HOST = """
import sys
from control_core.actuators.can.motor_process import MotorProcess
from control_core.subject import subject_preset
motor = MotorProcess(subject_preset("A").plant())
motor.start()
print(motor.pid, flush=True)
sys.stdin.read()
"""


def test_a_host_that_is_killed_takes_its_motor_with_it() -> None:
    """The control process killed (kill -9) leaves no motor process behind."""
    host = subprocess.Popen(
        [sys.executable, "-c", HOST], cwd=REPO_ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert host.stdout is not None
        motor_pid = int(host.stdout.readline())
        assert os.path.exists(f"/proc/{motor_pid}")
        host.kill()
        host.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        while not _ended(motor_pid):
            assert time.monotonic() < deadline, "the motor process outlived its host"
            time.sleep(0.02)
    finally:
        host.kill()
        host.wait()


def _ended(pid: int) -> bool:
    """True once ``pid`` is gone or a zombie (its parent, killed, cannot reap it; init will)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True


def test_what_a_motor_process_cannot_be_is_refused_before_any_process_starts() -> None:
    with pytest.raises(ValueError, match="command-clocked"):
        MotorProcess(PLANT, step_per_command_s=0.001)
    with pytest.raises(ValueError, match="motor_id"):
        MotorProcess(PLANT, motor_id=0)
    from control_core.actuators.can.emulated import create

    with pytest.raises(ValueError, match="plant_clock='wall'"):
        create(plant=PLANT, plant_clock="command", motor_process=True)


def test_the_wearer_torque_never_waits_for_a_motor_that_is_behind() -> None:
    """The loop thread sends it every tick: a child that reads nothing (stopped here) costs
    undelivered messages, never a blocked tick."""
    motor = MotorProcess(PLANT)
    motor.start()
    try:
        assert motor.pid is not None
        os.kill(motor.pid, signal.SIGSTOP)
        started = time.monotonic()
        for _ in range(50_000):  # far more than the socket holds
            motor.set_wearer_torque(1.0)
        assert time.monotonic() - started < 5.0
        assert motor.undelivered > 0
    finally:
        if motor.pid is not None:
            os.kill(motor.pid, signal.SIGCONT)
        stopping = time.monotonic()
        motor.stop()
    assert not motor.running
    assert time.monotonic() - stopping < motor.stop_timeout_s  # stopped when told, not killed at the timeout
    assert motor.counters["error"] is None
