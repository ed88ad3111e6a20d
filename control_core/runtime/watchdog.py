"""Watching a control process from its parent: hangs, deaths, and the motor's release.

A control process that dies leaves its motor as it was: an AK motor in MIT mode keeps
applying its last command. So the parent:

- takes a control process that writes no tick for ``hang_timeout_s`` as hung (once its
  loop has ended, stopping the actuator may take ``teardown_timeout_s`` instead) and
  kills it (:class:`HangWatch`);
- after a death or a kill, releases the motor from a connection of its own when the
  backend's motor outlives the process (:func:`release_motor`, through
  :func:`~control_core.actuators.registry.release_actuator`);
- ends the session as faulted with a reason that says what happened
  (:func:`death_reason`), the release's outcome included.
"""

from __future__ import annotations

import logging
import math

from control_core.actuators.registry import release_actuator

_log = logging.getLogger(__name__)

HANG_TIMEOUT_S = 0.5
"""Default for ``hang_timeout_s``: five times the longest host stall measured here (~0.1 s)."""
TEARDOWN_TIMEOUT_S = 10.0
"""Default for ``teardown_timeout_s``: longest the child may take, after its last tick, to
stop the actuator and report the end (a CAN bus shutdown, a trace file flushed: its
writer is given 5 s)."""
KILL_WAIT_S = 2.0
"""Longest the parent waits for a killed child's pipe to close before it ends the session."""


class HangWatch:
    """Notices a control process that stopped writing ticks.

    Args:
        hang_timeout_s: Silence that counts as a hang while the loop runs.
        teardown_timeout_s: Silence allowed after the loop reported its end.

    Concurrency: used by the parent's reader thread only.
    """

    def __init__(self, hang_timeout_s: float, teardown_timeout_s: float) -> None:
        self.hang_timeout_s = hang_timeout_s
        self.teardown_timeout_s = teardown_timeout_s
        self._last_n = -1
        self._last_tick_s = -math.inf
        self.hung_for_s: float | None = None
        """How long it had been silent when it was taken as hung (None: never)."""
        self.killed_at_s = math.inf

    def progressed(self, written: int, now_s: float) -> None:
        """Record the ring's write counter as read at ``now_s``."""
        if written != self._last_n:
            self._last_n, self._last_tick_s = written, now_s

    def hung(self, now_s: float, written_again: int, loop_ended: bool) -> float | None:
        """The silence when the process is hung now, else None.

        ``written_again`` is the counter read once more just before deciding: the
        reader thread may itself have been held up between its last read and the clock.
        """
        if self.hung_for_s is not None:
            return None
        limit_s = self.teardown_timeout_s if loop_ended else self.hang_timeout_s
        silent_s = now_s - self._last_tick_s
        if silent_s > limit_s and written_again == self._last_n:
            self.hung_for_s = silent_s
            self.killed_at_s = now_s
            return silent_s
        return None

    def kill_overdue(self, now_s: float) -> bool:
        """True when a killed process has still not closed its pipe after :data:`KILL_WAIT_S`."""
        return self.hung_for_s is not None and now_s - self.killed_at_s > KILL_WAIT_S


def release_motor(backend: str, options: dict[str, object]) -> tuple[bool | None, str]:
    """Release the motor of a dead control process.

    Returns:
        Whether the motor confirmed it (None: the backend needs no release), and the
        text to append to the session's reason.
    """
    try:
        released = release_actuator(backend, **options)
    except Exception:
        _log.exception("releasing the %s motor failed", backend)
        released = False
    if released is None:
        return None, ""
    return released, "; motor released" if released else "; the motor did not confirm the release"


def death_reason(exit_code: int | None, hung_for_s: float | None, loop_ended: bool) -> str:
    """Why a control process ended without its END, in words."""
    if hung_for_s is not None and loop_ended:
        return (
            f"the control process was still stopping the actuator {hung_for_s:.1f} s after its last tick and was killed"
        )
    if hung_for_s is not None:
        return f"the control process stopped responding (no tick for {hung_for_s:.2f} s) and was killed"
    return f"the control process ended unexpectedly (exit code {exit_code})"
