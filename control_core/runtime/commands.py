"""What can be asked of a running loop, and the e-stop signal it checks at every tick.

Commands (:class:`Command`) are taken at the start of the next tick, in the order they
were submitted: stop, fault, new safety limits, new gain limits. The e-stop is not a
command: it is a signal (:class:`LocalEstop` in one process, :class:`SharedEstop`
across processes, :class:`LineEstop` on a button shared by several processes) the loop
reads at every tick, so it never queues behind anything.
"""

from __future__ import annotations

import enum
import multiprocessing
from multiprocessing.context import BaseContext
from multiprocessing.sharedctypes import Synchronized
from typing import Any, NamedTuple, Protocol

from control_core.controllers import GainLimits
from control_core.safety import SafetyLimits


class CommandKind(enum.Enum):
    """Kinds of command to a running loop."""

    STOP = "stop"
    """End through the safe stop with outcome ``stopped``."""
    FAULT = "fault"
    """Trip the supervisor from outside (e.g. the recorder failed): ``faulted``."""
    SAFETY_LIMITS = "safety_limits"
    """Replace the supervisor's limits."""
    GAIN_LIMITS = "gain_limits"
    """Replace the adaptive laws' gain limits."""


class Command(NamedTuple):
    """One command: its kind, and the reason or the limits it carries."""

    kind: CommandKind
    reason: str = ""
    limits: SafetyLimits | GainLimits | None = None

    @classmethod
    def stop(cls, reason: str) -> Command:
        """The normal stop."""
        return cls(CommandKind.STOP, reason)

    @classmethod
    def fault(cls, reason: str) -> Command:
        """A fault raised from outside the loop."""
        return cls(CommandKind.FAULT, reason)

    @classmethod
    def safety_limits(cls, limits: SafetyLimits) -> Command:
        """New supervisor limits."""
        return cls(CommandKind.SAFETY_LIMITS, "safety limits changed", limits)

    @classmethod
    def gain_limits(cls, limits: GainLimits) -> Command:
        """New gain limits."""
        return cls(CommandKind.GAIN_LIMITS, "gain limits changed", limits)


class EstopSignal(Protocol):
    """The e-stop as the loop sees it: a flag read at every tick, and its reason."""

    @property
    def raised(self) -> bool:
        """True once an e-stop was requested."""
        ...

    def raise_estop(self, reason: str) -> None:
        """Request the e-stop (idempotent: the first reason is kept)."""
        ...

    def reason(self) -> str:
        """Why it was requested ("" before)."""
        ...


class LocalEstop:
    """The e-stop signal of a loop in this process (a plain attribute, set from any thread)."""

    def __init__(self) -> None:
        self._raised = False
        self._reason = ""

    @property
    def raised(self) -> bool:
        return self._raised

    def raise_estop(self, reason: str) -> None:
        if not self._raised:
            self._reason = reason  # in place before the flag that makes the loop read it
            self._raised = True

    def reason(self) -> str:
        return self._reason


ESTOP_REASON_BYTES = 256


class SharedEstop:
    """The e-stop signal in shared memory: raised in one process, read by the loop in another.

    Pass it to the child process as a ``Process`` argument (it pickles its shared
    memory handles, which only works while the child is being spawned).
    """

    def __init__(self, ctx: BaseContext | None = None) -> None:
        ctx = ctx or multiprocessing.get_context("spawn")
        self._flag: Synchronized[int] = ctx.Value("i", 0, lock=False)
        self._text: Any = ctx.RawArray("c", ESTOP_REASON_BYTES)

    @property
    def raised(self) -> bool:
        return bool(self._flag.value)

    def raise_estop(self, reason: str) -> None:
        if not self._flag.value:
            self._text.raw = reason.encode("utf-8")[: ESTOP_REASON_BYTES - 1].ljust(ESTOP_REASON_BYTES, b"\0")
            self._flag.value = 1

    def reason(self) -> str:
        return bytes(self._text.raw).rstrip(b"\0").decode("utf-8", "replace")


class EstopLine:
    """An e-stop button shared by processes: a press counter and the last press' reason.

    Made once per server, before any process that presses or watches it is spawned, and
    handed to each of them as a ``Process`` argument (like :class:`SharedEstop`). A
    process that only presses it (the e-stop listener) never needs the server's
    interpreter lock; a loop watches it through :class:`LineEstop`.
    """

    def __init__(self, ctx: BaseContext | None = None) -> None:
        ctx = ctx or multiprocessing.get_context("spawn")
        self._presses: Synchronized[int] = ctx.Value("Q", 0)
        self._text: Any = ctx.RawArray("c", ESTOP_REASON_BYTES)
        self._session: Synchronized[int] = ctx.Value("q", -1, lock=False)

    @property
    def presses(self) -> int:
        """How many times the button was pressed since it was made."""
        return int(self._presses.value)

    def press(self, reason: str) -> None:
        """Press the button (any process): every loop watching it stops at its next tick."""
        with self._presses.get_lock():
            self._text.raw = reason.encode("utf-8")[: ESTOP_REASON_BYTES - 1].ljust(ESTOP_REASON_BYTES, b"\0")
            self._presses.value += 1

    def reason(self) -> str:
        """The reason of the last press."""
        return bytes(self._text.raw).rstrip(b"\0").decode("utf-8", "replace")

    @property
    def session_id(self) -> int | None:
        """The session a press would stop, as its owner last set it (None: none)."""
        value = int(self._session.value)
        return None if value < 0 else value

    @session_id.setter
    def session_id(self, value: int | None) -> None:
        self._session.value = -1 if value is None else int(value)


class LineEstop:
    """The e-stop signal of one session on an :class:`EstopLine`: raised by any press after ``baseline``.

    Args:
        line: The shared button.
        baseline: Presses before this session's start (earlier presses do not stop it).
    """

    def __init__(self, line: EstopLine, baseline: int) -> None:
        self._line = line
        self._baseline = baseline

    @property
    def raised(self) -> bool:
        return self._line.presses != self._baseline

    def raise_estop(self, reason: str) -> None:
        if not self.raised:
            self._line.press(reason)

    def reason(self) -> str:
        return self._line.reason() if self.raised else ""
