"""The subject's model over time, and the identifications that may replace it.

- A :class:`SubjectModel` is one version of a subject's plant overrides with where it
  came from (:attr:`SubjectModel.provenance`): ``anthropometric`` (Winter's table and
  the assumed friction, damping, stiffness and rest angle, with any overrides the
  subject was created with), ``entered by hand on <date>`` (a therapist changed the
  overrides), or ``identified from session <N> on <date>`` (an accepted fit of a
  pendulum test; ``identified from tracking session <N> on <date>`` for one of a
  tracking session). Every
  version stays: the newest is the current one; the subject row keeps its overrides.
- An :class:`IdentificationRecord` is one fit of a pendulum test or a tracking
  session (``options["source"]``: ``pendulum`` or ``tracking``), run in the
  background by the server: ``running``, then ``done`` (a model to accept),
  ``refused`` (the data cannot be identified: ``reason`` says why) or ``failed``
  (an unexpected error, or the server ended before it finished).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from datetime import datetime
from typing import Any

ANTHROPOMETRIC = "anthropometric"
"""Provenance of the model a subject is created with."""


def entered_provenance(moment: datetime) -> str:
    """Provenance of overrides changed by hand."""
    return f"entered by hand on {moment.date().isoformat()}"


def identified_provenance(session_id: int, moment: datetime, kind: str = "session") -> str:
    """Provenance of an accepted identification of ``session_id`` recorded at ``moment``.

    ``kind`` names the session: ``session`` for a pendulum test, ``tracking session``
    for one identified from its tracking alone.
    """
    return f"identified from {kind} {session_id} on {moment.date().isoformat()}"


class IdentificationStatus(enum.StrEnum):
    """Where an identification is."""

    RUNNING = "running"
    DONE = "done"
    REFUSED = "refused"
    FAILED = "failed"


@dataclass(frozen=True, slots=True)
class SubjectModel:
    """One version of a subject's model.

    Attributes:
        id: Row id.
        subject_id: The subject.
        version: 1 for the model the subject was created with, then 2, 3...
        plant_overrides: The overrides of that version.
        provenance: Where it came from (see the module docstring).
        source_session_id: The identified session (None otherwise, or once deleted).
        identification_id: The accepted identification (None otherwise).
        created_at: When it became current.
    """

    id: int
    subject_id: int
    version: int
    plant_overrides: dict[str, Any]
    provenance: str
    source_session_id: int | None
    identification_id: int | None
    created_at: datetime

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "id": self.id,
            "subject_id": self.subject_id,
            "version": self.version,
            "plant_overrides": dict(self.plant_overrides),
            "provenance": self.provenance,
            "source_session_id": self.source_session_id,
            "identification_id": self.identification_id,
            "created_at": self.created_at.isoformat(),
        }


@dataclass(frozen=True, slots=True)
class IdentificationRecord:
    """One identification of a pendulum test or a tracking session.

    Attributes:
        id: Row id.
        session_id: The session identified.
        subject_id: Its subject (None for a session without one).
        status: An :class:`IdentificationStatus` value.
        reason: Why it was refused or failed (``cannot identify: ...``).
        options: What was asked (``source``, scale source, reflex, trials, delay).
        result: The fit and, for a pendulum test, its indices and curves (see
            ``sessions.reports.pendulum`` and ``sessions.reports.tracking``).
        created_at: When it was asked for.
        finished_at: When it ended (None while running).
        accepted_model_id: The subject model it became, once accepted.
    """

    id: int
    session_id: int
    subject_id: int | None
    status: str
    reason: str
    options: dict[str, Any]
    result: dict[str, Any]
    created_at: datetime
    finished_at: datetime | None
    accepted_model_id: int | None

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "id": self.id,
            "session_id": self.session_id,
            "subject_id": self.subject_id,
            "status": self.status,
            "reason": self.reason,
            "options": dict(self.options),
            "result": dict(self.result),
            "created_at": self.created_at.isoformat(),
            "finished_at": None if self.finished_at is None else self.finished_at.isoformat(),
            "accepted_model_id": self.accepted_model_id,
        }
