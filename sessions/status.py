"""What the session store adds to the loop's contract: the row status and its own events.

A start writes the session's row once, ``starting``, before anything moves. The row
becomes ``running`` when its loop has started, and takes the loop's
:class:`~control_core.contract.Outcome` at the end; a start the loop refused is closed
``refused`` with the refusal as its reason (nothing is deleted to undo a start).
``aborted`` is the store's own: a row found open after the process that recorded it has
gone. The recorder's failure is an event of the store's too
(:attr:`StoreEventKind.RECORDER_ERROR`).
"""

from __future__ import annotations

import enum

from control_core.contract import Outcome


class SessionStatus(enum.StrEnum):
    """Status of a session row."""

    STARTING = "starting"
    """Written by a start, before its loop runs (it becomes running, or refused)."""
    RUNNING = "running"
    COMPLETED = Outcome.COMPLETED.value
    STOPPED = Outcome.STOPPED.value
    ESTOPPED = Outcome.ESTOPPED.value
    FAULTED = Outcome.FAULTED.value
    ABORTED = "aborted"
    """The process recording the session ended before it did (found at the next start)."""
    REFUSED = "refused"
    """The loop refused to start (the reason says why): nothing moved, nothing was recorded."""


OPEN_STATUSES = frozenset({SessionStatus.STARTING, SessionStatus.RUNNING})
"""A session in one of these may still take samples and is finished once."""

UNEXERCISED = OPEN_STATUSES | {SessionStatus.REFUSED}
"""Sessions that are no exercise done (yet): left out of a patient's progress."""


def status_check_sql() -> str:
    """The SQL list of every status, for a table's CHECK (SQLite and PostgreSQL alike)."""
    return ", ".join(f"'{status.value}'" for status in SessionStatus)


class StoreEventKind(enum.StrEnum):
    """Events the session store records besides the loop's."""

    RECORDER_ERROR = "recorder_error"
    """A write failed; the session is being stopped."""


def status_of(outcome: Outcome | str) -> SessionStatus:
    """The row status for a loop outcome."""
    return SessionStatus(str(outcome))
