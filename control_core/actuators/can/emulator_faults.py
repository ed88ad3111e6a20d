"""Faults injected into the emulated AK motor, from any thread.

- :meth:`InjectedFaults.drop_replies` (n): the next n frames are handled but not answered.
- :meth:`InjectedFaults.go_silent` / :meth:`InjectedFaults.resume`: frames are neither
  handled nor answered (a motor cut off the bus); the motor keeps applying its last
  command meanwhile.
- :meth:`InjectedFaults.send_malformed` (n): the next n answers are malformed (3, 7 or 0
  data bytes, or a remote frame).
- :meth:`InjectedFaults.report_error` (code): answers carry that error code (0 clears it);
  the motor keeps applying torque, the host must react.
- :meth:`InjectedFaults.add_latency` (seconds): answers reach the bus that much later, in
  order, stamped with the time they were generated (a transport delay, as a USB adapter
  with hardware timestamps shows it).
- :meth:`InjectedFaults.stall` (seconds): the firmware thread stops once for that long;
  frames queue and are then answered in a burst (what a descheduled thread does).
"""

from __future__ import annotations

import threading
import time

import can

from control_core.validation import require_non_negative

MALFORMED_LENGTHS = (3, 7, 0, -1)
"""Lengths of the malformed answers, in turn (-1: a remote frame)."""


class InjectedFaults:
    """The faults the emulator's firmware thread applies (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._drop = 0
        self._malformed = 0
        self._malformed_sent = 0
        self._silent = False
        self._error_code = 0
        self._latency_s = 0.0
        self._stall_s = 0.0

    # -- injection (any thread) --------------------------------------------------------

    def drop_replies(self, n: int) -> None:
        """Handle the next ``n`` frames without answering them."""
        require_non_negative("n", n)
        with self._lock:
            self._drop = int(n)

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
            self._malformed = int(n)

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

    def clear(self) -> None:
        """Remove every injected fault."""
        with self._lock:
            self._drop = self._malformed = self._error_code = 0
            self._silent = False
            self._latency_s = self._stall_s = 0.0

    # -- use (the firmware thread) -----------------------------------------------------

    @property
    def silent(self) -> bool:
        """True while frames go unhandled."""
        return self._silent

    @property
    def error_code(self) -> int:
        """The error code answers carry."""
        return self._error_code

    @property
    def latency_s(self) -> float:
        """Delay of the answers."""
        return self._latency_s

    def take_stall(self) -> float:
        """The stall to sleep now (once), 0 when none."""
        with self._lock:
            stall, self._stall_s = self._stall_s, 0.0
        return stall

    def take_drop(self) -> bool:
        """True when this frame's answer is to be dropped."""
        with self._lock:
            if self._drop > 0:
                self._drop -= 1
                return True
        return False

    def take_malformed(self) -> int | None:
        """The length of this answer when it is to be malformed (-1: a remote frame), else None."""
        with self._lock:
            if self._malformed <= 0:
                return None
            self._malformed -= 1
            length = MALFORMED_LENGTHS[self._malformed_sent % len(MALFORMED_LENGTHS)]
            self._malformed_sent += 1
            return length

    def reply(self, reply_id: int, data: bytes) -> can.Message | None:
        """The motor's answer ``data`` as the faults let it out: None when dropped, else the
        frame (cut, or sent as a remote frame, when malformed)."""
        if self.take_drop():
            return None
        remote = False
        length = self.take_malformed()
        if length is not None:
            remote = length < 0
            data = b"" if remote else (data + b"\x00\x00")[:length]
        return can.Message(
            arbitration_id=reply_id,
            data=data,
            is_extended_id=False,
            is_remote_frame=remote,
            dlc=8 if remote else len(data),
            timestamp=time.time(),
            is_rx=False,
        )
