"""What the session store adds to the loop's contract: the row status and its own events.

A session row is ``running`` while its loop runs, then takes the loop's
:class:`~control_core.contract.Outcome`. ``aborted`` is the store's own: a row found
``running`` after the process that recorded it has gone. The recorder's failure is an
event of the store's too (:attr:`StoreEventKind.RECORDER_ERROR`).
"""

from __future__ import annotations

import enum

from control_core.contract import Outcome


class SessionStatus(enum.StrEnum):
    """Status of a session row."""

    RUNNING = "running"
    COMPLETED = Outcome.COMPLETED.value
    STOPPED = Outcome.STOPPED.value
    ESTOPPED = Outcome.ESTOPPED.value
    FAULTED = Outcome.FAULTED.value
    ABORTED = "aborted"
    """The process recording the session ended before it did (found at the next start)."""


class StoreEventKind(enum.StrEnum):
    """Events the session store records besides the loop's."""

    RECORDER_ERROR = "recorder_error"
    """A write failed; the session is being stopped."""


def status_of(outcome: Outcome | str) -> SessionStatus:
    """The row status for a loop outcome."""
    return SessionStatus(str(outcome))
