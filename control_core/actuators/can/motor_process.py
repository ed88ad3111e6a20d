"""The emulated AK motor in a process of its own, as a real motor has a processor of its own.

In the ``can-emulated`` backend's default form the emulator's firmware thread shares the
control process's interpreter: on a busy machine its answers then wait for the loop's
own process, and what a session measures is partly the emulator. :class:`MotorProcess`
runs the same :class:`~control_core.actuators.can.emulator.AkMotorEmulator` in a child
process (``python -m control_core.actuators.can.motor_process``), its firmware thread at
SCHED_FIFO just below the loop as before, and the driver talks to it over a
:class:`~control_core.actuators.can.socket_bus.SocketBus`: the same python-can bus
interface, frames only, with the same timestamps (both ends use ``time.time()``).

A second socket pair carries what is not on the bus: the emulator's options once, then
the wearer's torque, the reported temperature and injected faults in; "ready" and, at
the end, the emulator's counters out (pickled tuples between the two ends of one private
socket pair). ``step_per_command_s`` is refused: a command-clocked plant is for exact
comparisons, which want the emulator in the loop's process.

Life time. The child ends when told to stop, when its firmware thread ends, or when
either socket's other end closes: a control process that dies, even killed, takes its
motor with it. A child that does not stop within ``stop_timeout_s`` is killed.

Concurrency: :meth:`MotorProcess.start` and :meth:`MotorProcess.stop` from one thread; the
wearer, temperature and fault calls from the thread that runs the actuator.
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import select
import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from control_core.actuators.base import ActuatorInitError
from control_core.actuators.can.emulator import AkMotorEmulator
from control_core.actuators.can.socket_bus import SocketBus, packet_pair
from control_core.plant import PlantParams

__all__ = ["MotorProcess", "RemoteFaults"]

_log = logging.getLogger(__name__)

_ROOT = Path(__file__).resolve().parents[3]
_MESSAGE_MAX = 1 << 16

FAULTS = ("drop_replies", "go_silent", "resume", "send_malformed", "report_error", "add_latency", "stall", "clear")
"""The ``InjectedFaults`` methods that reach a motor in its own process."""


class RemoteFaults:
    """The injections of :class:`~control_core.actuators.can.emulator_faults.InjectedFaults`, sent to the
    motor's process (nothing is read back)."""

    def __init__(self, motor: MotorProcess) -> None:
        self._motor = motor

    def __getattr__(self, name: str) -> Any:
        if name not in FAULTS:
            raise AttributeError(f"{name!r}: a motor in its own process takes only {', '.join(FAULTS)}")

        def inject(*args: Any) -> None:
            if not self._motor._send(("fault", name, args)):
                raise RuntimeError(f"the fault {name} did not reach the motor's process")

        return inject


class MotorProcess:
    """An :class:`AkMotorEmulator` in a child process (see the module docstring).

    Args:
        plant: The leg it drives.
        start_timeout_s: How long :meth:`start` waits for the child to answer on the bus.
        stop_timeout_s: How long :meth:`stop` waits for it to end before killing it.
        **emulator: :class:`AkMotorEmulator`'s keywords (checked here, before any process
            starts), except ``step_per_command_s``.
    """

    def __init__(
        self, plant: PlantParams, *, start_timeout_s: float = 20.0, stop_timeout_s: float = 3.0, **emulator: Any
    ) -> None:
        if emulator.get("step_per_command_s") is not None:
            raise ValueError("step_per_command_s: a command-clocked motor runs in the loop's process")
        checked = AkMotorEmulator(plant, **emulator)  # the same validation, and its defaults to read
        self.model, self.motor_id, self.reply_id = checked.model, checked.motor_id, checked.reply_id
        self.channel = checked.channel
        self.faults = RemoteFaults(self)
        self.counters: dict[str, Any] = {}
        """The emulator's counters as the child reported them when it stopped (empty before)."""
        self.start_timeout_s = start_timeout_s
        self.stop_timeout_s = stop_timeout_s
        self._options = {"plant": plant, **emulator, "channel": self.channel}
        self._bus_here, self._bus_there = packet_pair()
        self._ctl_here, self._ctl_there = packet_pair()
        self._ctl_here.setblocking(False)  # the loop thread sends the wearer's torque: it never waits
        self._undelivered = 0
        self.bus = SocketBus(self._bus_here, channel=self.channel)
        """The driver's end of the bus."""
        self._proc: subprocess.Popen[bytes] | None = None
        self._before_start: list[tuple[Any, ...]] = []
        self._stopped = False

    @property
    def pid(self) -> int | None:
        """The child's process id (None before :meth:`start`)."""
        return None if self._proc is None else self._proc.pid

    @property
    def running(self) -> bool:
        """True while the child runs."""
        return self._proc is not None and self._proc.poll() is None

    def start(self) -> None:
        """Start the child and wait until its motor answers on the bus.

        Raises:
            ActuatorInitError: The child did not start, or said why it could not.
        """
        if self._proc is not None:
            return
        if self._stopped:
            raise RuntimeError("a motor process cannot be restarted")
        fds = (self._bus_there.fileno(), self._ctl_there.fileno())
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, (str(_ROOT), os.environ.get("PYTHONPATH"))))}
        command = [sys.executable, "-m", "control_core.actuators.can.motor_process", *map(str, fds)]
        try:
            self._proc = subprocess.Popen(command, pass_fds=fds, env=env, stdin=subprocess.DEVNULL)
        except OSError as exc:
            self.stop()
            raise ActuatorInitError(f"the emulated motor's process did not start: {exc}") from exc
        self._bus_there.close()
        self._ctl_there.close()
        self._send(("start", self._options, self._before_start))
        answer = self._receive(self.start_timeout_s)
        if answer is None or answer[0] != "ready":
            why = "no answer" if answer is None else answer[1]
            self.stop()
            raise ActuatorInitError(f"the emulated motor's process did not start: {why}")

    def stop(self) -> None:
        """Stop the child (its counters land in :attr:`counters`) and close both ends. Safe twice."""
        if self._stopped:
            return
        self._stopped = True
        proc = self._proc
        if proc is not None and proc.poll() is None:
            try:
                if not self._send(("stop",)):  # its socket is full: the end of it says stop
                    self._ctl_here.shutdown(socket.SHUT_WR)
                answer = self._receive(self.stop_timeout_s)
                if answer is not None and answer[0] == "stopped":
                    self.counters = dict(answer[1])
                proc.wait(timeout=self.stop_timeout_s)
            except (OSError, subprocess.TimeoutExpired):
                _log.warning("emulated motor process %s did not stop; killed", proc.pid)
                proc.kill()
                proc.wait()
        for sock in (self._ctl_here, self._bus_there, self._ctl_there):
            sock.close()
        self.bus.shutdown()

    def set_wearer_torque(self, tau_h_nm: float) -> None:
        """Set the wearer's torque acting on the joint."""
        self._send(("wearer", tau_h_nm))

    def set_temperature(self, temperature_c: float) -> None:
        """Set the reported temperature."""
        self._send(("temperature", temperature_c))

    def _send(self, message: tuple[Any, ...]) -> bool:
        """Send ``message`` to the child without waiting; whether it went (or was queued before the start)."""
        if self._proc is None and message[0] != "start":
            self._before_start.append(message)  # carried out before the motor starts
            return True
        try:
            self._ctl_here.send(pickle.dumps(message))
            return True
        except OSError as exc:  # a full socket (the child is behind) or a child that is gone
            self._undelivered += 1
            if self._undelivered == 1:
                _log.warning(
                    "emulated motor process: %s not delivered (%s); later misses only counted", message[0], exc
                )
            return False

    @property
    def undelivered(self) -> int:
        """Messages to the child that could not be sent (its socket full, or the child gone)."""
        return self._undelivered

    def _receive(self, timeout_s: float) -> tuple[Any, ...] | None:
        try:
            ready, _, _ = select.select([self._ctl_here], [], [], timeout_s)
            packet = self._ctl_here.recv(_MESSAGE_MAX) if ready else b""
        except OSError:
            return None  # the child is gone
        return pickle.loads(packet) if packet else None


# -- the child ----------------------------------------------------------------------------


def _apply(emulator: AkMotorEmulator, message: tuple[Any, ...]) -> bool:
    """Carry out one message from the parent; False when it says stop."""
    kind = message[0]
    if kind == "wearer":
        emulator.set_wearer_torque(float(message[1]))
    elif kind == "temperature":
        emulator.set_temperature(float(message[1]))
    elif kind == "fault" and message[1] in FAULTS:
        inject: Callable[..., None] = getattr(emulator.faults, message[1])
        inject(*message[2])
    return bool(kind != "stop")


def _counters(emulator: AkMotorEmulator) -> dict[str, Any]:
    return {
        "frames_received": emulator.frames_received,
        "replies_sent": emulator.replies_sent,
        "send_failures": emulator.send_failures,
        "realtime_granted": emulator.realtime_granted,
        "error": None if emulator.error is None else str(emulator.error),
    }


def child_main(bus_fd: int, ctl_fd: int) -> int:
    """The child: build the emulator from the parent's options, answer on the bus until told to stop."""
    ctl = socket.socket(fileno=ctl_fd)
    bus = SocketBus(socket.socket(fileno=bus_fd))
    packet = ctl.recv(_MESSAGE_MAX)
    if not packet:
        return 0
    _, options, before_start = pickle.loads(packet)
    try:
        emulator = AkMotorEmulator(**options)
        for message in before_start:
            _apply(emulator, message)
        emulator.start(bus)
    except Exception as exc:
        ctl.send(pickle.dumps(("error", f"{type(exc).__name__}: {exc}")))
        return 1
    ctl.send(pickle.dumps(("ready",)))
    try:
        while emulator.running:
            ready, _, _ = select.select([ctl], [], [], 0.2)
            if not ready:
                continue
            packet = ctl.recv(_MESSAGE_MAX)
            if not packet or not _apply(emulator, pickle.loads(packet)):
                break
    finally:
        emulator.stop()
        with contextlib.suppress(OSError):  # the parent may be gone
            ctl.send(pickle.dumps(("stopped", _counters(emulator))))
    return 0


if __name__ == "__main__":
    sys.exit(child_main(int(sys.argv[1]), int(sys.argv[2])))
