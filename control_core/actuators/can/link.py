"""The CAN side of one AK motor: the bus, numbered frames, reply matching, the trace.

:class:`MitLink` sends frames and collects their replies for :class:`~control_core.actuators.can.driver.AkMitMotor`
(which adds the motor's modes and the joint's calibration). Configured the python-can
way (``interface``, ``channel``, ``bitrate``, extra ``bus_options``), so socketcan,
pcan, kvaser, slcan or gs_usb work unchanged; or hand it an open ``bus``. Frames go out
on the standard 11-bit id ``motor_id``; replies are expected on ``reply_id`` (the
firmware's master id, 0 by default) with the motor id in byte 0. A ``bitrate`` of None
leaves it to python-can's own configuration (``can.conf``, ``CAN_*`` variables).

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

import logging
import math
import os
import time
from collections.abc import Mapping
from typing import Any

import can

from control_core.actuators.base import ActuatorInitError, ActuatorOperationError
from control_core.actuators.can.clock import wall_minus_monotonic_s
from control_core.actuators.can.codec import (
    REPLY_LENGTH_LONG,
    REPLY_LENGTH_SHORT,
    MalformedFrameError,
    MotorRanges,
    MotorReply,
    unpack_reply,
)
from control_core.actuators.can.reply_matcher import PendingFrame, ReplyArrival, ReplyMatcher
from control_core.actuators.can.trace import CanTraceRecorder
from control_core.validation import require_non_negative, require_positive

_log = logging.getLogger(__name__)

_BURST_GRACE_S = 0.0002
"""End a window only once no reply arrived for this long (bursts come ~0.1 ms apart)."""
_BURST_GRACE_MAX_S = 0.001
"""Longest a window is extended past its timeout for a burst."""
_MAX_DRAIN_FRAMES = 256
_SEND_TIMEOUT_S = 0.001
_TIMESTAMP_SANITY_S = 1.0

Answer = tuple[PendingFrame, ReplyArrival]
"""A frame sent and the reply that answers it."""


class MitLink:
    """One AK motor's frames on a CAN bus (see the module docstring).

    Args:
        ranges: The motor's fixed-point ranges (its firmware's table).
        motor_id: The motor's CAN id, 1..255.
        interface, channel, bitrate, ignore_config, bus_options: For ``can.Bus``.
        bus: An open bus to use instead (not shut down by :meth:`close`).
        reply_id: Arbitration id of the replies; None accepts any id (alone on the bus).
        use_bus_timestamps: Match replies by their bus timestamps.
        timestamp_tolerance_s: Clock tolerance of that comparison.
        late_horizon_s: Frames unanswered for this long are written off.
        trace_path: Write every frame there with ``can.Logger`` (suffix picks the format).

    Concurrency: one thread uses a link; the trace writer has a thread of its own.
    """

    def __init__(
        self,
        ranges: MotorRanges,
        motor_id: int,
        *,
        interface: str | None = None,
        channel: str | int | None = None,
        bitrate: int | None = None,
        ignore_config: bool = False,
        bus_options: Mapping[str, Any] | None = None,
        bus: can.BusABC | None = None,
        reply_id: int | None = 0,
        use_bus_timestamps: bool = True,
        timestamp_tolerance_s: float = 0.0001,
        late_horizon_s: float = 0.05,
        trace_path: str | os.PathLike[str] | None = None,
    ) -> None:
        if not 1 <= motor_id <= 0xFF:
            raise ValueError(f"motor_id: must be 1..255, got {motor_id}")
        if reply_id is not None and not 0 <= reply_id <= 0x7FF:
            raise ValueError(f"reply_id: must be a standard id 0..0x7FF, got {reply_id}")
        require_positive("late_horizon_s", late_horizon_s)
        require_non_negative("timestamp_tolerance_s", timestamp_tolerance_s)
        self.ranges = ranges
        self.motor_id = motor_id
        self.reply_id = reply_id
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
        self._wall_offset_s = wall_minus_monotonic_s()
        self._trace: CanTraceRecorder | None = None
        self._matcher = ReplyMatcher(late_horizon_s=late_horizon_s, tolerance_s=timestamp_tolerance_s)
        self._seq = 0
        self._last_rx_mono_s = -math.inf
        self.malformed_frames = 0
        self.error_frames = 0

    # -- counters ---------------------------------------------------------------------

    @property
    def frames_sent(self) -> int:
        """Frames sent since construction (the next frame's sequence number)."""
        return self._seq

    def counters(self) -> dict[str, int]:
        """Frames sent; replies answered in their window, late, missing; malformed and error frames."""
        m = self._matcher
        return {
            "frames_sent": self._seq,
            "replies_ok": m.replies_ok,
            "replies_late": m.replies_late,
            "replies_missing": m.replies_missing,
            "malformed_frames": self.malformed_frames,
            "error_frames": self.error_frames,
        }

    # -- the bus ----------------------------------------------------------------------

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close`."""
        return self._bus is not None

    def open(self) -> None:
        """Open the bus (and the trace).

        Raises:
            ActuatorInitError: The bus or the trace file cannot be opened.
        """
        self._wall_offset_s = wall_minus_monotonic_s()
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
                self.close()
                raise ActuatorInitError(f"cannot open CAN trace {self.trace_path}: {exc}") from exc

    def close(self) -> None:
        """Close the trace and the bus (a bus handed in stays open). Never raises."""
        bus, self._bus = self._bus, None
        trace, self._trace = self._trace, None
        if trace is not None:
            try:
                trace.close()
            except Exception:
                _log.warning("CAN trace: closing failed", exc_info=True)
        if bus is not None and bus is not self._given_bus:
            try:
                bus.shutdown()
            except Exception:
                _log.warning("CAN bus: shutdown failed", exc_info=True)

    def send(self, data: bytes) -> None:
        """Send a frame to the motor and number it.

        Raises:
            ActuatorOperationError: The bus is closed or refused the frame.
        """
        bus = self._bus
        if bus is None:
            raise ActuatorOperationError("the bus is not open")
        msg = can.Message(arbitration_id=self.motor_id, data=data, is_extended_id=False, is_rx=False)
        wall_s = time.time()
        mono_s = wall_s - self._wall_offset_s  # the same instant (see ``clock``)
        msg.timestamp = wall_s
        try:
            bus.send(msg, timeout=_SEND_TIMEOUT_S)
        except can.CanError as exc:
            raise ActuatorOperationError(f"send failed: {exc}") from exc
        self._matcher.sent(self._seq, wall_s, mono_s)
        self._seq += 1
        if self._trace is not None:
            self._trace.record(msg)

    def _recv(self, timeout_s: float) -> can.Message | None:
        bus = self._bus
        if bus is None:
            raise ActuatorOperationError("the bus is not open")
        try:
            return bus.recv(timeout=timeout_s)
        except can.CanError as exc:
            raise ActuatorOperationError(f"receive failed: {exc}") from exc

    def exchange(self, timeout_s: float) -> Answer | None:
        """Collect replies until the newest frame is answered or its window ends.

        Returns:
            The newest frame answered in this window and its reply (a decodable one), or
            None (no usable answer: the reading is stale).
        """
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
        fresh = matcher.fresh
        return None if fresh is None or fresh[1].reply is None else fresh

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
