"""The ``can`` backend: a T-Motor AK-series motor in MIT mode, torque control, python-can.

Configured the python-can way (``interface``, ``channel``, ``bitrate``), so socketcan,
pcan, kvaser, slcan or gs_usb work unchanged; or hand it an open ``bus``. Commands go out
on the standard 11-bit id ``motor_id`` with kp = kd = 0 and the torque as feed-forward;
replies are expected on ``reply_id`` (the firmware's master id, 0 by default) with the
motor id in byte 0.

Timing contract with the control loop (one tick = ``read()`` then ``write()``):
``read()`` returns the reply to the previous ``write()``, waiting at most
``reply_timeout_s`` from the call for it (plus at most 1 ms while a burst of late
replies is still arriving, see 3. below). In a 1 kHz loop the reply therefore has the
rest of the previous tick plus ``reply_timeout_s`` to come back. If it has not, the last
reading is returned with ``fresh=False`` and its original ``timestamp_s``, so a caller
sees how old it is. A ``read()`` with no command sent since the last one only drains the
bus and returns ``fresh=False``.

Matching replies to commands. The MIT reply carries no sequence number, so the driver
numbers every frame it sends (``seq``; the enter-motor-mode frame of ``start()`` is 0)
and matches replies with three facts and one assumption:

1. The firmware answers every frame once, in order (first in, first out).
2. A reply cannot answer a command sent after the reply was on the bus: each frame's
   bus timestamp (``msg.timestamp``) is compared with the host's ``time.time()`` taken
   just before each send (``use_bus_timestamps``, tolerance ``timestamp_tolerance_s``).
   A reply that was on the bus before the current command went out is late for an
   older command, however late the host reads it (a USB adapter's delay, a slow
   thread), and is never taken as the answer to the current command. So a fresh
   reading always holds data the motor sent after the current command was sent.
3. A reply put on the bus after the current command could answer it, or be the late
   answer to an older command whose window closed (the motor itself was late). When as
   many such replies arrive as commands are owed, first-in first-out settles it (a
   stalled motor catching up in a burst; the window waits up to 1 ms longer while a
   burst is still arriving, and a burst cut short by that limit is matched first-in
   first-out too, leaving the current command unanswered). When the window ends with a
   single such reply, the older commands' replies are taken as lost and that reply as
   the answer to the current command: replies do get lost (``N`` lost replies cost
   exactly ``N`` stale reads), and a motor answers within a fraction of a millisecond.
   If instead the motor was late, the reading is still data sent after the current
   command (2.); only the counters and ``last_reply_seq`` are then off.

The assumption in 3 misleads the driver when a link adds a steady delay of more than a
tick and stamps frames on the host when it reads them (no bus timestamps, or
``use_bus_timestamps=False``): delayed replies are then taken for newer commands. Set
``use_bus_timestamps=False`` only for interfaces whose timestamps are not on the host's
``time.time()`` clock. Commands unanswered for ``late_horizon_s`` are written off.

Counters: ``replies_ok`` (answered within their window), ``replies_late`` (answered
after the window closed, or a reply that matches no owed command), ``replies_missing``
(windows that ended without a usable answer, counted when they end; a late answer then
also counts in ``replies_late``), ``malformed_frames`` (frames on the reply id that do not
decode; such a frame is taken as the motor's unusable answer), ``error_frames``.

Tracing: with ``trace_path`` every frame sent and received is written with python-can's
own ``can.Logger`` (``.asc``, ``.blf``, ``.log``, ...) from a writer thread, so file I/O
never runs in the control thread.

Concurrency: like every actuator, one thread uses it. The trace writer thread touches
only the logger.
"""

from __future__ import annotations

import dataclasses
import inspect
import logging
import math
import os
import time
from collections.abc import Mapping
from typing import Any

import can

from control_core.actuators.base import (
    Actuator,
    ActuatorError,
    ActuatorInitError,
    ActuatorOperationError,
    ActuatorReading,
    ActuatorTimeoutError,
)
from control_core.actuators.can.codec import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    REPLY_LENGTH_LONG,
    REPLY_LENGTH_SHORT,
    SET_ZERO,
    MalformedFrameError,
    MotorRanges,
    MotorReply,
    error_name,
    motor_ranges,
    pack_command,
    unpack_reply,
)
from control_core.actuators.can.reply_matcher import ReplyArrival, ReplyMatcher
from control_core.actuators.can.trace import CanTraceRecorder
from control_core.plant import PlantParams
from control_core.validation import require_non_negative, require_positive

_log = logging.getLogger(__name__)

_BURST_GRACE_S = 0.0002
"""End a window only once no reply arrived for this long (bursts come ~0.1 ms apart)."""
_BURST_GRACE_MAX_S = 0.001
"""Longest a window is extended past ``reply_timeout_s`` for a burst."""
_MAX_DRAIN_FRAMES = 256
_SEND_TIMEOUT_S = 0.001
_TIMESTAMP_SANITY_S = 1.0
_GENERIC_OPTIONS = frozenset({"period_s", "initial_angle_rad"})


class AkMitMotor(Actuator):
    """A T-Motor AK-series motor in MIT mode, driven in torque.

    Args:
        interface: python-can interface name (``"socketcan"``, ``"pcan"``, ``"virtual"``...);
            None lets python-can read it from its configuration.
        channel: python-can channel (``"can0"``, ``"PCAN_USBBUS1"``...).
        bitrate: Bus bitrate in bit/s, None to leave it to the interface / configuration.
        motor_id: The motor's CAN id, 1..255 (commands use it as the standard id).
        model: A key of :data:`~control_core.actuators.can.codec.MOTOR_MODELS`.
        torque_limit_nm: Command clamp; at most the model's torque range (the default).
        reply_timeout_s: Longest ``read()`` waits for the reply to the last command.
        init_timeout_s: Longest ``start()`` (and ``set_zero()``) waits for the reply.
        exit_timeout_s: Longest ``stop()`` waits for the reply to the exit frame.
        late_horizon_s: Commands unanswered for this long are written off.
        reply_id: Arbitration id of the replies (the firmware's master id); None accepts
            any id, only safe when this motor is alone on the bus.
        use_bus_timestamps: Match replies by their bus timestamps (see module docstring).
        timestamp_tolerance_s: Clock tolerance when comparing bus timestamps with send times.
        trace_path: Write a CAN trace there (suffix picks the format: .asc, .blf, .log...).
        bus: An open python-can bus to use instead of creating one; it is not shut down
            by ``stop()``.
        ignore_config: Passed to ``can.Bus``: ignore ``can.conf`` and ``CAN_*`` variables.
        bus_options: More keyword arguments for ``can.Bus`` (interface specific).
    """

    name = "can"

    def __init__(
        self,
        *,
        interface: str | None = None,
        channel: str | int | None = None,
        bitrate: int | None = 1_000_000,
        motor_id: int = 1,
        model: str = "AK80-9",
        torque_limit_nm: float | None = None,
        reply_timeout_s: float = 0.0008,
        init_timeout_s: float = 0.1,
        exit_timeout_s: float = 0.02,
        late_horizon_s: float = 0.05,
        reply_id: int | None = 0,
        use_bus_timestamps: bool = True,
        timestamp_tolerance_s: float = 0.0001,
        trace_path: str | os.PathLike[str] | None = None,
        bus: can.BusABC | None = None,
        ignore_config: bool = False,
        bus_options: Mapping[str, Any] | None = None,
    ) -> None:
        self.ranges: MotorRanges = motor_ranges(model)
        model_max_nm = self.ranges.torque_max_nm
        limit_nm = model_max_nm if torque_limit_nm is None else torque_limit_nm
        super().__init__(torque_limit_nm=limit_nm)
        if self.torque_limit_nm > model_max_nm:
            raise ValueError(f"torque_limit_nm: {limit_nm} exceeds the {model} range of {model_max_nm} N m")
        if not 1 <= motor_id <= 0xFF:
            raise ValueError(f"motor_id: must be 1..255, got {motor_id}")
        if reply_id is not None and not 0 <= reply_id <= 0x7FF:
            raise ValueError(f"reply_id: must be a standard id 0..0x7FF, got {reply_id}")
        require_positive("reply_timeout_s", reply_timeout_s)
        require_positive("init_timeout_s", init_timeout_s)
        require_positive("exit_timeout_s", exit_timeout_s)
        require_positive("late_horizon_s", late_horizon_s)
        require_non_negative("timestamp_tolerance_s", timestamp_tolerance_s)
        self.model = model
        self.motor_id = motor_id
        self.reply_id = reply_id
        self.reply_timeout_s = reply_timeout_s
        self.init_timeout_s = init_timeout_s
        self.exit_timeout_s = exit_timeout_s
        self.use_bus_timestamps = use_bus_timestamps
        self.trace_path = trace_path
        self._bus_kwargs: dict[str, Any] = dict(bus_options or {})
        if bitrate is not None:
            self._bus_kwargs["bitrate"] = bitrate
        self._interface = interface
        self._channel = channel
        self._ignore_config = ignore_config
        self._given_bus = bus
        self._bus: can.BusABC | None = None
        self._trace: CanTraceRecorder | None = None
        self._matcher = ReplyMatcher(late_horizon_s=late_horizon_s, tolerance_s=timestamp_tolerance_s)
        self._seq = 0
        self._last_rx_mono_s = -math.inf
        self._last_reading = ActuatorReading(0.0, 0.0, 0.0, 0.0, fresh=False)
        self.last_reply_seq: int | None = None
        """Sequence number of the frame the latest fresh reading answers."""
        self.malformed_frames = 0
        self.error_frames = 0
        self.exit_confirmed = False
        """True once the motor answered the exit-motor-mode frame in ``stop()``."""

    # -- counters ---------------------------------------------------------------------

    @property
    def replies_ok(self) -> int:
        """Replies that answered their command within its window."""
        return self._matcher.replies_ok

    @property
    def replies_late(self) -> int:
        """Replies that came after their command's window closed (or matched nothing)."""
        return self._matcher.replies_late

    @property
    def replies_missing(self) -> int:
        """Command windows that ended without a usable reply."""
        return self._matcher.replies_missing

    @property
    def frames_sent(self) -> int:
        """Frames sent since construction (the next frame's sequence number)."""
        return self._seq

    def counters(self) -> dict[str, int]:
        """All counters, for status snapshots."""
        return {
            "frames_sent": self._seq,
            "replies_ok": self.replies_ok,
            "replies_late": self.replies_late,
            "replies_missing": self.replies_missing,
            "malformed_frames": self.malformed_frames,
            "error_frames": self.error_frames,
        }

    # -- Actuator hooks -----------------------------------------------------------------

    def fault_name(self, code: int) -> str:
        """The AK-series name of an error code (see ``codec.ERROR_CODE_NAMES``)."""
        return error_name(code)

    def _start(self) -> ActuatorReading:
        try:
            self._open()
            self._send(ENTER_MOTOR_MODE)
            reading = self._exchange(self.init_timeout_s)
        except ActuatorError as exc:
            self._close()
            raise ActuatorInitError(f"{self.name}: motor {self.motor_id}: {exc}") from exc
        if not reading.fresh:
            self._close()
            raise ActuatorInitError(
                f"{self.name}: motor {self.motor_id} did not answer enter-motor-mode within {self.init_timeout_s} s"
            )
        return reading

    def _read(self) -> ActuatorReading:
        if self._bus is None:
            return dataclasses.replace(self._last_reading, fresh=False)
        return self._exchange(self.reply_timeout_s)

    def _write(self, torque_nm: float) -> None:
        self._send(pack_command(self.ranges, 0.0, 0.0, 0.0, 0.0, torque_nm))

    def _stop(self) -> None:
        self.last_command_nm = 0.0
        try:
            if self._bus is not None:
                self._send(pack_command(self.ranges, 0.0, 0.0, 0.0, 0.0, 0.0))
                self._exchange(self.reply_timeout_s)
                self._send(EXIT_MOTOR_MODE)
                self.exit_confirmed = self._exchange(self.exit_timeout_s).fresh
        except Exception:  # stop must not raise: the bus may already be dead
            _log.warning("%s: motor %d: stop could not reach the motor", self.name, self.motor_id, exc_info=True)
        finally:
            self._close()

    def release(self, *, attempts: int = 3, timeout_s: float = 0.2) -> bool:
        """Zero the torque and take the motor out of motor mode, without a session.

        For a process other than the one that drove the motor, once that one has died:
        the firmware keeps applying the last command until it is told otherwise. On a bus
        of its own, up to ``attempts`` times until the motor answers the exit frame:
        a zero-torque command (its reply awaited up to ``timeout_s``, so it cannot be
        taken for the exit frame's), then exit motor mode (reply awaited up to
        ``timeout_s``). The exit frame is sent even when the zero-torque command could
        not be. The bus is closed at the end. Never raises.

        Returns:
            True when the motor answered the exit frame.
        """
        if self.active:
            _log.error("%s: motor %d: release() is for a motor this driver has not started", self.name, self.motor_id)
            return False
        try:
            self._open()
        except ActuatorInitError:
            _log.warning("%s: motor %d: cannot open the bus to release it", self.name, self.motor_id, exc_info=True)
            return False
        self.last_command_nm = 0.0
        self.exit_confirmed = False
        try:
            for _attempt in range(attempts):
                for frame in (pack_command(self.ranges, 0.0, 0.0, 0.0, 0.0, 0.0), EXIT_MOTOR_MODE):
                    try:
                        self._send(frame)
                        answered = self._exchange(timeout_s).fresh
                    except Exception:
                        _log.warning("%s: motor %d: release frame failed", self.name, self.motor_id, exc_info=True)
                        answered = False
                    if frame == EXIT_MOTOR_MODE and answered:
                        self.exit_confirmed = True
                        return True
            return False
        finally:
            self._close()

    def set_zero(self) -> ActuatorReading:
        """Make the current position the motor's zero (calibration, leg at a known pose).

        Raises:
            ActuatorOperationError: The actuator is not active or the bus failed.
            ActuatorTimeoutError: No reply within ``init_timeout_s``.
        """
        if not self.active:
            raise ActuatorOperationError(f"{self.name}: set_zero needs an active actuator")
        self._send(SET_ZERO)
        reading = self._exchange(self.init_timeout_s)
        if not reading.fresh:
            raise ActuatorTimeoutError(f"{self.name}: no reply to set-zero within {self.init_timeout_s} s")
        return reading

    # -- bus ----------------------------------------------------------------------------

    def _open(self) -> None:
        if self._given_bus is not None:
            self._bus = self._given_bus
        else:
            try:
                self._bus = can.Bus(
                    channel=self._channel,
                    interface=self._interface,
                    ignore_config=self._ignore_config,
                    **self._bus_kwargs,
                )
            except Exception as exc:
                raise ActuatorInitError(f"cannot open CAN bus: {exc}") from exc
        if self.trace_path is not None:
            try:
                self._trace = CanTraceRecorder(self.trace_path)
            except (OSError, ValueError) as exc:
                raise ActuatorInitError(f"cannot open CAN trace {self.trace_path}: {exc}") from exc

    def _close(self) -> None:
        bus, self._bus = self._bus, None
        trace, self._trace = self._trace, None
        if trace is not None:
            try:
                trace.close()
            except Exception:
                _log.warning("%s: closing the CAN trace failed", self.name, exc_info=True)
        if bus is not None and bus is not self._given_bus:
            try:
                bus.shutdown()
            except Exception:
                _log.warning("%s: shutting the CAN bus down failed", self.name, exc_info=True)

    def _send(self, data: bytes) -> None:
        bus = self._bus
        if bus is None:
            raise ActuatorOperationError(f"{self.name}: the bus is not open")
        msg = can.Message(arbitration_id=self.motor_id, data=data, is_extended_id=False, is_rx=False)
        wall_s = time.time()
        mono_s = time.monotonic()
        msg.timestamp = wall_s
        try:
            bus.send(msg, timeout=_SEND_TIMEOUT_S)
        except can.CanError as exc:
            raise ActuatorOperationError(f"{self.name}: send failed: {exc}") from exc
        self._matcher.sent(self._seq, wall_s, mono_s)
        self._seq += 1
        if self._trace is not None:
            self._trace.record(msg)

    def _recv(self, timeout_s: float) -> can.Message | None:
        bus = self._bus
        if bus is None:
            raise ActuatorOperationError(f"{self.name}: the bus is not open")
        try:
            return bus.recv(timeout=timeout_s)
        except can.CanError as exc:
            raise ActuatorOperationError(f"{self.name}: receive failed: {exc}") from exc

    def _exchange(self, timeout_s: float) -> ActuatorReading:
        """Collect replies until the newest frame is answered or its window ends."""
        matcher = self._matcher
        matcher.fresh = None
        start_s = time.monotonic()
        matcher.expire(start_s)
        deadline_s = start_s + timeout_s
        hard_deadline_s = deadline_s + _BURST_GRACE_MAX_S
        drained = 0
        while True:
            if not matcher.awaiting:
                if drained >= _MAX_DRAIN_FRAMES:
                    break
                msg = self._recv(0.0)
                if msg is None:
                    break
                drained += 1
                self._on_frame(msg)
                continue
            now_s = time.monotonic()
            wait_s = deadline_s - now_s
            if wait_s <= 0.0:
                since_rx_s = now_s - self._last_rx_mono_s
                if matcher.holding and since_rx_s < _BURST_GRACE_S and now_s < hard_deadline_s:
                    wait_s = min(_BURST_GRACE_S - since_rx_s, hard_deadline_s - now_s)
                else:
                    matcher.finish_window()
                    continue
            msg = self._recv(wait_s)
            if msg is not None:
                self._on_frame(msg)
        return self._reading()

    def _on_frame(self, msg: can.Message) -> None:
        rx_mono_s = time.monotonic()
        if self._trace is not None:
            msg.channel = None
            self._trace.record(msg)
        if msg.is_error_frame:
            self.error_frames += 1
            return
        if msg.is_extended_id or (self.reply_id is not None and msg.arbitration_id != self.reply_id):
            return
        data = bytes(msg.data)
        if (
            not msg.is_remote_frame
            and len(data) in (REPLY_LENGTH_SHORT, REPLY_LENGTH_LONG)
            and data[0] != self.motor_id
        ):
            return  # another motor's reply
        self._last_rx_mono_s = rx_mono_s
        reply: MotorReply | None
        if msg.is_remote_frame:
            reply = None
        else:
            try:
                reply = unpack_reply(self.ranges, data)
            except MalformedFrameError:
                reply = None
        if reply is None:
            self.malformed_frames += 1
        now_wall_s = time.time()
        generated_wall_s = now_wall_s
        if self.use_bus_timestamps and abs(msg.timestamp - now_wall_s) < _TIMESTAMP_SANITY_S:
            generated_wall_s = msg.timestamp
        self._matcher.arrived(ReplyArrival(reply, generated_wall_s, rx_mono_s))

    def _sample_time_s(self, received_mono_s: float) -> float:
        """When the motor took the sample of a reply: its reception time (a real motor runs in real time)."""
        return received_mono_s

    def _reading(self) -> ActuatorReading:
        fresh = self._matcher.fresh
        reply = None if fresh is None else fresh[1].reply
        if fresh is None or reply is None:
            return dataclasses.replace(self._last_reading, fresh=False)
        pending, arrival = fresh
        reading = ActuatorReading(
            angle_rad=reply.position_rad,
            velocity_rad_s=reply.velocity_rad_s,
            torque_nm=reply.torque_nm,
            timestamp_s=arrival.received_mono_s,
            fresh=True,
            temperature_c=reply.temperature_c,
            error_code=reply.error_code,
            sample_time_s=self._sample_time_s(arrival.received_mono_s),
        )
        self._last_reading = reading
        self.last_reply_seq = pending.seq
        return reading


def create(
    *,
    plant: PlantParams | None = None,
    model: str = "AK80-9",
    torque_limit_nm: float | None = None,
    **options: Any,
) -> AkMitMotor:
    """Registry factory for ``can``: ``options`` are :class:`AkMitMotor`'s keywords.

    The torque limit defaults to the smaller of the model's range and the plant's
    actuator limit (when a plant is given). The loop's generic options (``period_s``,
    ``initial_angle_rad``) are ignored; any other unknown option is logged and ignored.
    """
    driver = {name: value for name, value in options.items() if name in _DRIVER_OPTIONS}
    warn_unknown_options("can", {name: value for name, value in options.items() if name not in _DRIVER_OPTIONS})
    if torque_limit_nm is None and plant is not None:
        torque_limit_nm = min(plant.torque_limit_nm, motor_ranges(model).torque_max_nm)
    return AkMitMotor(model=model, torque_limit_nm=torque_limit_nm, **driver)


def release(**options: Any) -> bool:
    """Registry releaser for ``can``: :meth:`AkMitMotor.release` on the bus ``options`` name.

    ``options`` are those the session's :func:`create` was given; a ``trace_path`` is
    left out so the session's trace file is kept as the session wrote it. Never raises.
    """
    try:
        driver = create(**{name: value for name, value in options.items() if name != "trace_path"})
    except Exception:
        _log.exception("can: cannot build the driver to release the motor")
        return False
    return driver.release()


_DRIVER_OPTIONS = frozenset(inspect.signature(AkMitMotor.__init__).parameters) - {"self"}
"""Keyword options of the driver, passed on by :func:`create`."""


def warn_unknown_options(backend: str, options: Mapping[str, object]) -> None:
    """Log the options a registry factory ignores (except the loop's generic ones)."""
    unknown = sorted(set(options) - _GENERIC_OPTIONS)
    if unknown:
        _log.warning("%s backend: ignoring unknown options %s", backend, ", ".join(unknown))
