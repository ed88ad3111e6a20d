"""Identification of a recorded tracking session alone (torque known, wearer relaxed).

The identifications are the pendulum tests' (``GET /api/identifications/{id}``, ``POST
/api/identifications/{id}/accept`` in :mod:`server.routes.pendulum`); only how one is
started and listed per session is here.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, status

from server.deps import IdentificationDep, StoreDep
from server.errors import WRITE, answers, require_writable
from server.schemas.common import PathId
from server.schemas.pendulum import IdentificationOut, TrackingIdentifyBody

router = APIRouter(prefix="/api/sessions", tags=["identification"])

SessionId = PathId


@router.post(
    "/{session_id}/identifications",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=IdentificationOut,
    responses=answers(*WRITE, 404, 409, 429, 503, 507),
    dependencies=[Depends(require_writable)],
)
def identify_tracking_session(
    session_id: SessionId, identification: IdentificationDep, body: TrackingIdentifyBody | None = None
) -> dict[str, Any]:
    """Identify the leg's dynamics from a finished tracking session, in the background (poll the answer's ``id``)."""
    return identification.start_tracking(session_id, body or TrackingIdentifyBody()).to_dict()


@router.get(
    "/{session_id}/identifications",
    response_model=list[IdentificationOut],
    responses=answers(404, 422, 503),
)
def list_session_identifications(session_id: SessionId, store: StoreDep) -> list[dict[str, Any]]:
    """The session's identifications (from its tracking, or of a pendulum test), oldest first."""
    store.queries.get_session(session_id)
    return [r.to_dict() for r in store.queries.list_identifications(session_id=session_id)]
