"""An emulated AK-series motor on python-can's ``virtual`` bus (the ``can-emulated`` backend's motor).

:class:`AkMotorEmulator` runs in its own thread on a virtual channel of its own and
answers every frame addressed to its motor id as the MIT-mode firmware does: the enter,
exit and set-zero frames, and commands, each with one reply of the current state
(position, velocity, torque, and in 8-byte replies temperature and error code). In motor
mode it applies the MIT law (:mod:`~control_core.actuators.can.mit_law`), also held to the
plant's actuator limit; outside motor mode none. The torque drives the plant of eq. 1
(:func:`control_core.plant.plant_step`) with a settable wearer torque.

Plant clock. By default (``step_per_command_s=None``) the plant runs on the wall clock:
before each frame is handled, and at least every millisecond while idle, the plant
advances by the time elapsed since its last update (at most ``max_advance_s`` at once,
in semi-implicit Euler sub-steps of at most ``substep_s``) under the torque that acted
over that time; then the frame takes effect and the reply reports the state at that
moment. This is what a real motor does: the leg keeps moving when the loop is late or
the bus goes quiet, and a reply shows the state when the command arrived (one tick older
than the ``sim`` backend's reading, which shows the state after the period). For a
comparison with ``sim`` that is exact up to the frame quantisation, give
``step_per_command_s=period_s``: each command frame then advances the plant by exactly
that, with the new torque, before the reply, and idle time does not move it
(:func:`control_core.actuators.can.emulated.create` with ``plant_clock="command"``).

Mount. The motor sits on the joint as a real one does: its position is
``p = mount_direction * (q - mount_offset_rad) - zero``, where ``zero`` is stored by the
set-zero frame (the motor then stays silent for ``zero_silence_s``, as the AK firmware
does for about a second), and its torque field acts on the joint as
``mount_direction * torque_scale * t``. A driver whose device profile matches the mount
reads and drives the joint's own units.

Faults are injected through :attr:`AkMotorEmulator.faults`
(:class:`~control_core.actuators.can.emulator_faults.InjectedFaults`).

Timestamps: the emulator's bus keeps the timestamps it sets (``preserve_timestamps``),
the generation time on the host's ``time.time()`` clock.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import uuid
from collections import deque

import can

from control_core.actuators.can.clock import wall_minus_monotonic_s
from control_core.actuators.can.codec import (
    CURRENT_FIRMWARE,
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    SET_ZERO,
    MitCommand,
    motor_ranges,
    pack_reply,
    unpack_command,
)
from control_core.actuators.can.emulator_faults import InjectedFaults
from control_core.actuators.can.frame_log import FrameLog, FrameRecord
from control_core.actuators.can.mit_law import mit_field_nm
from control_core.plant import PlantParams, PlantState, plant_step
from control_core.realtime import request_realtime_priority
from control_core.validation import require_finite, require_positive

_log = logging.getLogger(__name__)

_IDLE_TICK_S = 0.001
_SEND_TIMEOUT_S = 0.01
_WIRE_LATENCY_S = 0.0001  # a frame on a 1 Mbit/s bus plus the motor's decoding
_LATE_FRAME_S = 0.1  # how late this thread may read a frame and still act on it at its time


class AkMotorEmulator:
    """An AK-series motor in MIT mode, emulated on a python-can virtual channel.

    Args:
        plant: The leg it drives.
        model: Motor model (ranges of the frames).
        firmware: The firmware's range table.
        mount_direction: +1 or -1, how the motor sits on the joint.
        mount_offset_rad: Joint angle where the motor's raw position is zero.
        torque_scale: Joint torque per unit of the torque field (the drive).
        zero_silence_s: How long the motor is silent after a set-zero frame.
        motor_id: Its CAN id.
        reply_id: Arbitration id of its replies (the firmware's master id).
        initial_angle_rad: Starting angle, at rest.
        temperature_c: Reported temperature.
        reply_length: 8 (with temperature and error code) or 6.
        step_per_command_s: None for the wall-clock plant, else the fixed time each
            command frame advances the plant (see module docstring).
        max_advance_s: Longest wall-clock time integrated at once.
        substep_s: Longest integration sub-step.
        channel: Virtual channel name; a unique one by default.
        realtime_priority: When set, the firmware thread asks for SCHED_FIFO at this
            priority (a real motor does not share the host's CPU; a real-time control
            thread could otherwise starve the emulator). It wakes only for frames and
            once a millisecond. Refusal is not an error (see :attr:`realtime_granted`).

    Concurrency: :meth:`start` / :meth:`stop` from one thread; the fault and wearer
    methods and the read-only properties from any thread.
    """

    def __init__(
        self,
        plant: PlantParams,
        *,
        model: str = "AK80-9",
        firmware: str = CURRENT_FIRMWARE,
        mount_direction: int = 1,
        mount_offset_rad: float = 0.0,
        torque_scale: float = 1.0,
        zero_silence_s: float = 1.0,
        motor_id: int = 1,
        reply_id: int = 0,
        initial_angle_rad: float = -1.5,
        temperature_c: float = 30.0,
        reply_length: int = 8,
        step_per_command_s: float | None = None,
        max_advance_s: float = 0.1,
        substep_s: float = 0.00025,
        channel: str | None = None,
        realtime_priority: int | None = None,
    ) -> None:
        if not 1 <= motor_id <= 0xFF:
            raise ValueError(f"motor_id: must be 1..255, got {motor_id}")
        if not 0 <= reply_id <= 0x7FF:
            raise ValueError(f"reply_id: must be a standard id 0..0x7FF, got {reply_id}")
        if reply_length not in (6, 8):
            raise ValueError(f"reply_length: must be 6 or 8, got {reply_length}")
        if step_per_command_s is not None:
            require_positive("step_per_command_s", step_per_command_s)
        require_positive("max_advance_s", max_advance_s)
        require_positive("substep_s", substep_s)
        if mount_direction not in (1, -1):
            raise ValueError(f"mount_direction: must be +1 or -1, got {mount_direction!r}")
        require_finite("mount_offset_rad", mount_offset_rad)
        require_positive("torque_scale", torque_scale)
        require_finite("zero_silence_s", zero_silence_s)
        self.plant = plant
        self.ranges = motor_ranges(model, firmware)
        self.model = model
        self.firmware = firmware
        self.mount_direction = mount_direction
        self.mount_offset_rad = mount_offset_rad
        self.torque_scale = torque_scale
        self.zero_silence_s = zero_silence_s
        self.faults = InjectedFaults()
        self.motor_id = motor_id
        self.reply_id = reply_id
        self.reply_length = reply_length
        self.step_per_command_s = step_per_command_s
        self.max_advance_s = max_advance_s
        self.substep_s = substep_s
        self.channel = channel or f"ak-emulator-{uuid.uuid4().hex}"
        self.realtime_priority = realtime_priority
        self.realtime_granted = False  # whether the OS granted ``realtime_priority`` to the firmware thread
        self._lock = threading.Lock()
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        self._bus: can.BusABC | None = None
        self._state = PlantState(initial_angle_rad, 0.0)
        self._zero_rad = 0.0
        self._zeroing_until_s = -math.inf
        self._motor_mode = False
        self._command: MitCommand | None = None
        self._tau_h_nm = 0.0
        self._applied_torque_nm = 0.0
        self._field_nm = 0.0
        self._temperature_c = temperature_c
        self._outbox: deque[tuple[float, can.Message]] = deque()
        self._last_due_s = 0.0
        self._replies_sent = 0
        self._send_failures = 0
        self._frame_log = FrameLog()
        self.error: BaseException | None = None
        """The exception that ended the thread, if one did."""

    # -- life cycle -------------------------------------------------------------------

    def start(self, bus: can.BusABC | None = None) -> None:
        """Open the virtual bus, or answer on ``bus`` (shut down with the thread), and start the thread (once)."""
        if self._thread is not None:
            if self._stop_event.is_set():
                raise RuntimeError("an emulator cannot be restarted")
            return
        self._bus = bus or can.Bus(
            interface="virtual", channel=self.channel, ignore_config=True, preserve_timestamps=True
        )
        self._thread = threading.Thread(target=self._run, name=f"ak-emulator:{self.channel}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and close the bus. Safe to call twice or before ``start``."""
        self._stop_event.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)
            if thread.is_alive():
                _log.warning("AK emulator %s: thread did not stop within 2 s", self.channel)

    @property
    def running(self) -> bool:
        """True while the firmware thread runs."""
        return self._thread is not None and self._thread.is_alive()

    # -- observation ------------------------------------------------------------------

    @property
    def state(self) -> PlantState:
        """True joint state."""
        with self._lock:
            return self._state

    @property
    def motor_mode(self) -> bool:
        """True in motor mode."""
        with self._lock:
            return self._motor_mode

    @property
    def wearer_torque_nm(self) -> float:
        """The wearer's torque acting on the joint."""
        with self._lock:
            return self._tau_h_nm

    @property
    def applied_torque_nm(self) -> float:
        """Torque the motor applies now."""
        with self._lock:
            return self._applied_torque_nm

    @property
    def frames_received(self) -> int:
        """Frames addressed to this motor so far (their index is the driver's ``seq``)."""
        with self._lock:
            return self._frame_log.received

    @property
    def replies_sent(self) -> int:
        """Answers put on the bus (malformed ones included)."""
        with self._lock:
            return self._replies_sent

    @property
    def send_failures(self) -> int:
        """Answers the virtual bus refused."""
        with self._lock:
            return self._send_failures

    def frame_record(self, index: int) -> FrameRecord | None:
        """What happened to frame ``index`` (the newest 20 000 frames are kept: :mod:`.frame_log`)."""
        with self._lock:
            return self._frame_log.find(index)

    def reply_for_frame(self, index: int) -> bytes | None:
        """The answer to frame ``index``, None if it got none (or is too old)."""
        record = self.frame_record(index)
        return None if record is None else record.reply_data

    # -- inputs and faults ------------------------------------------------------------

    def set_wearer_torque(self, tau_h_nm: float) -> None:
        """Set the wearer's torque acting on the joint."""
        with self._lock:
            self._tau_h_nm = tau_h_nm if math.isfinite(tau_h_nm) else 0.0

    def set_temperature(self, temperature_c: float) -> None:
        """Set the reported temperature."""
        with self._lock:
            self._temperature_c = temperature_c

    # -- firmware thread ----------------------------------------------------------------

    def _run(self) -> None:
        bus = self._bus
        assert bus is not None
        if self.realtime_priority is not None:
            self.realtime_granted = request_realtime_priority(self.realtime_priority)
        last_s = time.monotonic()
        wall_offset_s = wall_minus_monotonic_s()
        try:
            while not self._stop_event.is_set():
                stall_s = self.faults.take_stall()
                if stall_s > 0.0:
                    time.sleep(stall_s)
                timeout_s = _IDLE_TICK_S
                if self._outbox:
                    timeout_s = min(timeout_s, max(0.0, self._outbox[0][0] - time.monotonic()))
                msg = bus.recv(timeout=timeout_s)
                now_s = time.monotonic()
                if self.step_per_command_s is None:
                    # A frame acts at its bus time (plus the wire's latency), not when this
                    # thread got round to it: the plant runs up to that instant only, so a
                    # late wake-up does not shift the sample the reply carries.
                    # An idle wake-up runs the plant to a little before now only: a frame
                    # stamped just before the wake-up may not have been read yet.
                    until_s = now_s - _LATE_FRAME_S if msg is None else msg.timestamp - wall_offset_s + _WIRE_LATENCY_S
                    until_s = min(max(until_s, last_s), now_s)
                    with self._lock:
                        self._advance(min(until_s - last_s, self.max_advance_s))
                    last_s = until_s
                if msg is not None:
                    self._handle(msg)
                self._flush(bus)
        except Exception as exc:
            self.error = exc
            _log.exception("AK emulator %s: firmware thread died", self.channel)
        finally:
            bus.shutdown()

    def _motor_position_locked(self) -> float:
        """What the motor's encoder reads: the joint angle through the mount, minus the stored zero."""
        return self.mount_direction * (self._state.angle_rad - self.mount_offset_rad) - self._zero_rad

    def _torque_locked(self) -> float:
        """The joint torque the motor applies now (and its torque field, kept for the reply)."""
        cmd = self._command
        if not self._motor_mode or cmd is None:
            self._field_nm = 0.0
            return 0.0
        d = self.mount_direction
        field = mit_field_nm(cmd, self._motor_position_locked(), d * self._state.velocity_rad_s, self.ranges)
        self._field_nm = field
        tau = d * self.torque_scale * field
        limit = self.plant.torque_limit_nm
        return -limit if tau < -limit else (limit if tau > limit else tau)

    def _advance(self, dt_s: float) -> None:
        if dt_s <= 0.0:
            return
        steps = max(1, math.ceil(dt_s / self.substep_s - 1e-9))
        h_s = dt_s / steps
        constant = self._command is None or (self._command.kp_nm_rad == 0.0 and self._command.kd_nm_s_rad == 0.0)
        if constant:
            tau = self._torque_locked()
            self._state = plant_step(self.plant, self._state, tau, self._tau_h_nm, dt_s, steps)
        else:
            for _ in range(steps):
                self._state = plant_step(self.plant, self._state, self._torque_locked(), self._tau_h_nm, h_s, 1)
        self._applied_torque_nm = self._torque_locked()

    def _handle(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.arbitration_id != self.motor_id:
            return
        sent_s = msg.timestamp
        with self._lock:
            data = bytes(msg.data)
            zeroing = time.monotonic() < self._zeroing_until_s
            if self.faults.silent or zeroing or len(data) != 8:
                self._frame_log.add(sent_s, None)
                return
            if data == ENTER_MOTOR_MODE:
                self._motor_mode = True
                self._command = None
            elif data == EXIT_MOTOR_MODE:
                self._motor_mode = False
                self._command = None
            elif data == SET_ZERO:
                self._zero_rad += self._motor_position_locked()
                self._zeroing_until_s = time.monotonic() + self.zero_silence_s
            else:
                cmd = unpack_command(self.ranges, data)
                if self._motor_mode:
                    self._command = cmd
                if self.step_per_command_s is not None:
                    self._advance(self.step_per_command_s)
            self._applied_torque_nm = self._torque_locked()
            reply = self._reply_locked()
            self._frame_log.add(sent_s, reply)
            if reply is not None:
                delay_s = self.faults.latency_s + (self.zero_silence_s if data == SET_ZERO else 0.0)
                due_s = max(time.monotonic() + delay_s, self._last_due_s)
                self._last_due_s = due_s
                self._outbox.append((due_s, reply))

    def _reply_locked(self) -> can.Message | None:
        data = pack_reply(
            self.ranges,
            self.motor_id,
            self._motor_position_locked(),
            self.mount_direction * self._state.velocity_rad_s,
            self._field_nm,
            *((self._temperature_c, self.faults.error_code) if self.reply_length == 8 else (None, None)),
        )
        return self.faults.reply(self.reply_id, data)

    def _flush(self, bus: can.BusABC) -> None:
        now_s = time.monotonic()
        while self._outbox and self._outbox[0][0] <= now_s:
            _, msg = self._outbox.popleft()
            try:
                bus.send(msg, timeout=_SEND_TIMEOUT_S)
            except can.CanError:
                with self._lock:
                    self._send_failures += 1
                continue
            with self._lock:
                self._replies_sent += 1
