"""The interface every session runner offers its owner (a server, a test, a script).

Two runners implement it: :class:`~control_core.runtime.runner.SessionRunner` (the loop
in a thread of this process) and
:class:`~control_core.runtime.process_runner.ProcessSessionRunner` (the same loop in a
control process of its own). The owner never needs to know which one it holds.
"""

from __future__ import annotations

import queue
import threading
from typing import Any, Protocol

from control_core.contract import Event, Outcome, Sample
from control_core.controllers import GainLimits
from control_core.runtime.commands import Command
from control_core.runtime.timing import TimingStats
from control_core.safety import SafetyLimits


class StartRefusedError(RuntimeError):
    """The session cannot start; the message says why."""


class LoopState:
    """The runner's life cycle, as its ``state`` property reports it."""

    IDLE = "idle"
    RUNNING = "running"
    STOPPING = "stopping"
    FINISHED = "finished"


class CommandMethods:
    """The command methods of a runner, each a :class:`Command` given to ``submit``.

    A runner implements :meth:`submit` (and the e-stop, which is not a command).
    """

    def submit(self, command: Command) -> None:
        """Queue ``command`` for the loop's next tick."""
        raise NotImplementedError

    def stop(self, reason: str = "stopped by operator") -> None:
        """End the session through the safe stop, outcome ``stopped``."""
        self.submit(Command.stop(reason))

    def fault(self, reason: str) -> None:
        """Trip the supervisor from outside (e.g. the recorder failed), outcome ``faulted``."""
        self.submit(Command.fault(reason))

    def update_safety_limits(self, limits: SafetyLimits) -> None:
        """Replace the supervisor's limits at the next tick (recorded as an event)."""
        self.submit(Command.safety_limits(limits))

    def update_gain_limits(self, limits: GainLimits) -> None:
        """Replace the controller's gain limits at the next tick (recorded as an event)."""
        self.submit(Command.gain_limits(limits))


class Runner(Protocol):
    """What a session runner offers.

    Concurrency: every method may be called from any thread; commands take effect at
    the loop's next tick, the e-stop at the next tick whatever else is queued.
    """

    samples: queue.Queue[Sample]
    """Per-tick samples, for the recorder (bounded; an overflow is counted, never waited on)."""
    events: queue.Queue[Event]
    """Events, ending with one END."""
    finished: threading.Event
    """Set once the session has ended and its END event is queued."""
    outcome: Outcome | None
    """How it ended (None while it runs)."""
    reason: str
    """Why it ended, or why it is ending."""

    def start(self) -> float:
        """Start the loop; returns the measured start angle (rad).

        Raises:
            StartRefusedError: With the reason (actuator, range of motion, trajectory).
        """
        ...

    def stop(self, reason: str = "stopped by operator") -> None:
        """End through the safe stop, outcome ``stopped``."""
        ...

    def estop(self, reason: str = "e-stop") -> None:
        """Emergency stop at the next tick (short safe stop)."""
        ...

    def fault(self, reason: str) -> None:
        """Trip the supervisor from outside the loop, outcome ``faulted``."""
        ...

    def update_safety_limits(self, limits: SafetyLimits) -> None:
        """New supervisor limits from the next tick (recorded as an event)."""
        ...

    def update_gain_limits(self, limits: GainLimits) -> None:
        """New gain limits from the next tick (recorded as an event)."""
        ...

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the end; True when the session has ended."""
        ...

    @property
    def state(self) -> str:
        """A :class:`LoopState` value."""
        ...

    @property
    def running(self) -> bool:
        """True until the session has ended."""
        ...

    @property
    def safety_limits(self) -> SafetyLimits:
        """The limits last given (enforced from the next tick at the latest)."""
        ...

    def timing(self) -> TimingStats:
        """The loop's timing statistics so far."""
        ...

    def snapshot(self) -> dict[str, Any]:
        """The latest tick's sample and the loop state (see ``runtime.snapshot``)."""
        ...
