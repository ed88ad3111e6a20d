"""An emulated AK-series motor on python-can's ``virtual`` bus (the ``can-emulated`` backend's motor).

:class:`AkMotorEmulator` runs in its own thread on a virtual channel of its own and
answers every frame addressed to its motor id as the MIT-mode firmware does: the enter,
exit and set-zero frames, and commands, each with one reply of the current state
(position, velocity, torque, and in 8-byte replies temperature and error code). In motor
mode it applies ``tau = kp (p_des - p) + kd (v_des - v) + t_ff`` clamped to the model's
torque range (and to the plant's actuator limit); outside motor mode it applies none.
The torque drives the plant of eq. 1 (:func:`control_core.plant.plant_step`) with a
settable wearer torque.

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

Faults, injected from any thread:

- :meth:`drop_replies` (n): the next n frames are handled but not answered.
- :meth:`go_silent` / :meth:`resume`: frames are neither handled nor answered (a motor
  cut off the bus); the motor keeps applying its last command meanwhile.
- :meth:`send_malformed` (n): the next n answers are malformed (3, 7 or 0 data bytes, or a
  remote frame).
- :meth:`report_error` (code): answers carry that error code (0 clears it); the motor
  keeps applying torque, the host must react.
- :meth:`add_latency` (seconds): answers reach the bus that much later, in order,
  stamped with the time they were generated (a transport delay, as a USB adapter with
  hardware timestamps shows it).
- :meth:`stall` (seconds): the firmware thread stops once for that long; frames queue and
  are then answered in a burst (what a descheduled thread does on this machine).

Timestamps: the emulator's bus keeps the timestamps it sets (``preserve_timestamps``),
the generation time on the host's ``time.time()`` clock.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
import uuid
from collections import deque
from typing import NamedTuple

import can

from control_core.actuators.can.codec import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    SET_ZERO,
    MitCommand,
    motor_ranges,
    pack_reply,
    unpack_command,
)
from control_core.plant import PlantParams, PlantState, plant_step
from control_core.validation import require_non_negative, require_positive

_log = logging.getLogger(__name__)

_IDLE_TICK_S = 0.001
_SEND_TIMEOUT_S = 0.01
_FRAME_LOG_LENGTH = 20_000
_MALFORMED_LENGTHS = (3, 7, 0, -1)  # -1: a remote frame


class FrameRecord(NamedTuple):
    """One frame the emulator received, and its answer.

    Attributes:
        frame_index: Frames addressed to this motor before it (the driver's ``seq``).
        command_timestamp_s: The frame's bus timestamp (``time.time()`` when it was sent).
        reply_data: The answer's data (malformed ones included), None when unanswered.
        reply_timestamp_s: The answer's bus timestamp, None when unanswered.
    """

    frame_index: int
    command_timestamp_s: float
    reply_data: bytes | None
    reply_timestamp_s: float | None


class AkMotorEmulator:
    """An AK-series motor in MIT mode, emulated on a python-can virtual channel.

    Args:
        plant: The leg it drives.
        model: Motor model (ranges of the frames).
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
        realtime_priority: When set, the firmware thread asks the OS for SCHED_FIFO at
            this priority (a real motor does not share the host's CPU; on a busy machine
            a real-time control thread could otherwise starve the emulator). It only
            wakes for frames and once a millisecond, so it cannot hog a core. Refusal
            is not an error (see :attr:`realtime_granted`).

    Concurrency: :meth:`start` / :meth:`stop` from one thread; the fault and wearer
    methods and the read-only properties from any thread.
    """

    def __init__(
        self,
        plant: PlantParams,
        *,
        model: str = "AK80-9",
        motor_id: int = 1,
        reply_id: int = 0,
        initial_angle_rad: float = -1.5,
        temperature_c: float = 30.0,
        reply_length: int = 8,
        step_per_command_s: float | None = None,
        max_advance_s: float = 0.005,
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
        self.plant = plant
        self.ranges = motor_ranges(model)
        self.model = model
        self.motor_id = motor_id
        self.reply_id = reply_id
        self.reply_length = reply_length
        self.step_per_command_s = step_per_command_s
        self.max_advance_s = max_advance_s
        self.substep_s = substep_s
        self.channel = channel or f"ak-emulator-{uuid.uuid4().hex}"
        self.realtime_priority = realtime_priority
        self.realtime_granted = False
        """Whether the OS granted ``realtime_priority`` to the firmware thread."""
        self._lock = threading.Lock()
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        self._bus: can.BusABC | None = None
        self._state = PlantState(initial_angle_rad, 0.0)
        self._zero_offset_rad = 0.0
        self._motor_mode = False
        self._command: MitCommand | None = None
        self._tau_h_nm = 0.0
        self._applied_torque_nm = 0.0
        self._temperature_c = temperature_c
        self._error_code = 0
        self._drop_remaining = 0
        self._malformed_remaining = 0
        self._malformed_sent = 0
        self._silent = False
        self._latency_s = 0.0
        self._stall_s = 0.0
        self._outbox: deque[tuple[float, can.Message]] = deque()
        self._last_due_s = 0.0
        self._frames_received = 0
        self._replies_sent = 0
        self._send_failures = 0
        self._frame_log: deque[FrameRecord] = deque(maxlen=_FRAME_LOG_LENGTH)
        self.error: BaseException | None = None
        """The exception that ended the thread, if one did."""

    # -- life cycle -------------------------------------------------------------------

    def start(self) -> None:
        """Open the virtual bus and start the firmware thread (once)."""
        if self._thread is not None:
            if self._stop_event.is_set():
                raise RuntimeError("an emulator cannot be restarted")
            return
        self._bus = can.Bus(interface="virtual", channel=self.channel, ignore_config=True, preserve_timestamps=True)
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
            return self._frames_received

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
        """What happened to frame ``index`` (the last 20 000 frames are kept)."""
        with self._lock:
            for record in reversed(self._frame_log):
                if record.frame_index == index:
                    return record
                if record.frame_index < index:
                    break
        return None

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

    def drop_replies(self, n: int) -> None:
        """Handle the next ``n`` frames without answering them."""
        require_non_negative("n", n)
        with self._lock:
            self._drop_remaining = int(n)

    def go_silent(self) -> None:
        """Neither handle nor answer frames until :meth:`resume`."""
        with self._lock:
            self._silent = True

    def resume(self) -> None:
        """End :meth:`go_silent`."""
        with self._lock:
            self._silent = False

    def send_malformed(self, n: int) -> None:
        """Answer the next ``n`` frames with malformed frames."""
        require_non_negative("n", n)
        with self._lock:
            self._malformed_remaining = int(n)

    def report_error(self, code: int) -> None:
        """Put ``code`` (0..255) in every answer; 0 clears it."""
        if not 0 <= code <= 0xFF:
            raise ValueError(f"code: must be 0..255, got {code}")
        with self._lock:
            self._error_code = code

    def add_latency(self, seconds: float) -> None:
        """Delay every answer by ``seconds`` on its way to the bus (0 removes the delay)."""
        require_non_negative("seconds", seconds)
        with self._lock:
            self._latency_s = seconds

    def stall(self, seconds: float) -> None:
        """Stop the firmware thread once for ``seconds``."""
        require_non_negative("seconds", seconds)
        with self._lock:
            self._stall_s = seconds

    def clear_faults(self) -> None:
        """Remove every injected fault."""
        with self._lock:
            self._drop_remaining = self._malformed_remaining = self._error_code = 0
            self._silent = False
            self._latency_s = self._stall_s = 0.0

    # -- firmware thread ----------------------------------------------------------------

    def _run(self) -> None:
        bus = self._bus
        assert bus is not None
        if self.realtime_priority is not None and hasattr(os, "sched_setscheduler"):
            try:  # pid 0: the calling thread, on Linux
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.realtime_priority))
                self.realtime_granted = True
            except OSError:
                self.realtime_granted = False
        last_s = time.monotonic()
        try:
            while not self._stop_event.is_set():
                with self._lock:
                    stall_s, self._stall_s = self._stall_s, 0.0
                if stall_s > 0.0:
                    time.sleep(stall_s)
                timeout_s = _IDLE_TICK_S
                if self._outbox:
                    timeout_s = min(timeout_s, max(0.0, self._outbox[0][0] - time.monotonic()))
                msg = bus.recv(timeout=timeout_s)
                now_s = time.monotonic()
                if self.step_per_command_s is None:
                    with self._lock:
                        self._advance(min(now_s - last_s, self.max_advance_s))
                    last_s = now_s
                if msg is not None:
                    self._handle(msg)
                self._flush(bus)
        except Exception as exc:
            self.error = exc
            _log.exception("AK emulator %s: firmware thread died", self.channel)
        finally:
            bus.shutdown()

    def _torque_locked(self) -> float:
        cmd = self._command
        if not self._motor_mode or cmd is None:
            return 0.0
        q, qd = self._state
        tau = cmd.kp_nm_rad * (cmd.position_rad - (q - self._zero_offset_rad))
        tau += cmd.kd_nm_s_rad * (cmd.velocity_rad_s - qd) + cmd.torque_nm
        # The model's range, and the actuator saturation of the plant (the same limit).
        hi = min(self.ranges.t_max_nm, self.plant.torque_limit_nm)
        lo = max(self.ranges.t_min_nm, -self.plant.torque_limit_nm)
        return lo if tau < lo else (hi if tau > hi else tau)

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
            index = self._frames_received
            self._frames_received += 1
            data = bytes(msg.data)
            if self._silent or len(data) != 8:
                self._frame_log.append(FrameRecord(index, sent_s, None, None))
                return
            if data == ENTER_MOTOR_MODE:
                self._motor_mode = True
                self._command = None
            elif data == EXIT_MOTOR_MODE:
                self._motor_mode = False
                self._command = None
            elif data == SET_ZERO:
                self._zero_offset_rad = self._state.angle_rad
            else:
                cmd = unpack_command(self.ranges, data)
                if self._motor_mode:
                    self._command = cmd
                if self.step_per_command_s is not None:
                    self._advance(self.step_per_command_s)
            self._applied_torque_nm = self._torque_locked()
            reply = self._reply_locked()
            if reply is None:
                self._frame_log.append(FrameRecord(index, sent_s, None, None))
            else:
                self._frame_log.append(FrameRecord(index, sent_s, bytes(reply.data), reply.timestamp))
                due_s = max(time.monotonic() + self._latency_s, self._last_due_s)
                self._last_due_s = due_s
                self._outbox.append((due_s, reply))

    def _reply_locked(self) -> can.Message | None:
        if self._drop_remaining > 0:
            self._drop_remaining -= 1
            return None
        q, qd = self._state
        data = pack_reply(
            self.ranges,
            self.motor_id,
            q - self._zero_offset_rad,
            qd,
            self._applied_torque_nm,
            *((self._temperature_c, self._error_code) if self.reply_length == 8 else (None, None)),
        )
        remote = False
        if self._malformed_remaining > 0:
            self._malformed_remaining -= 1
            length = _MALFORMED_LENGTHS[self._malformed_sent % len(_MALFORMED_LENGTHS)]
            self._malformed_sent += 1
            remote = length < 0
            data = b"" if remote else (data + b"\x00\x00")[:length]
        return can.Message(
            arbitration_id=self.reply_id,
            data=data,
            is_extended_id=False,
            is_remote_frame=remote,
            dlc=8 if remote else len(data),
            timestamp=time.time(),
            is_rx=False,
        )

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
