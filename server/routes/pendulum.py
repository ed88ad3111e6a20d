"""Pendulum tests: start, trials and indices, identification, acceptance; a subject's models over time."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, status

from server import session_requests
from server.convert import session_out, subject_out
from server.deps import IdentificationDep, ServiceDep, StoreDep
from server.errors import WRITE, answers, require_room_to_record, require_writable
from server.jobs.identification import load_record, pendulum_session
from server.passive_dynamics import model_versions, passive_dynamics
from server.schemas.common import PathId
from server.schemas.pendulum import IdentificationOut, IdentifyBody, PendulumStart, SubjectModelOut
from server.schemas.sessions import SessionOut
from sessions.reports.pendulum import trial_summaries

router = APIRouter(prefix="/api", tags=["pendulum"])

SessionId = PathId
Id = PathId


@router.post(
    "/pendulum-tests",
    status_code=status.HTTP_201_CREATED,
    response_model=SessionOut,
    responses=answers(*WRITE, 404, 409, 503, 507),
    dependencies=[Depends(require_room_to_record)],
)
def start_pendulum_test(body: PendulumStart, service: ServiceDep) -> dict[str, Any]:
    """Start a pendulum test (a session of kind ``pendulum``); 422 names a refused field."""
    return session_out(session_requests.start_pendulum(service, body))


@router.get("/pendulum-tests/{session_id}/trials", responses=answers(404, 409, 422, 503))
def get_trials(
    session_id: SessionId, store: StoreDep, points: Annotated[int, Query(ge=10, le=20_000)] = 800
) -> dict[str, Any]:
    """Each trial's release (angle from the release on, at most ``points`` points) and its indices."""
    info = pendulum_session(store, session_id)
    trials = trial_summaries(load_record(store, info), points)
    return {
        "session_id": session_id,
        "status": str(info.status),
        "protocol": info.config.get("pendulum"),
        "trials": trials,
    }


@router.post(
    "/pendulum-tests/{session_id}/identifications",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=IdentificationOut,
    responses=answers(*WRITE, 404, 409, 429, 503, 507),
    dependencies=[Depends(require_writable)],
)
def identify(session_id: SessionId, body: IdentifyBody, identification: IdentificationDep) -> dict[str, Any]:
    """Identify the shank's dynamics from the test, in the background (poll the answer's ``id``)."""
    return identification.start(session_id, body).to_dict()


@router.get(
    "/pendulum-tests/{session_id}/identifications",
    response_model=list[IdentificationOut],
    responses=answers(404, 409, 422, 503),
)
def list_identifications(session_id: SessionId, store: StoreDep) -> list[dict[str, Any]]:
    """The test's identifications, oldest first."""
    pendulum_session(store, session_id)
    return [r.to_dict() for r in store.queries.list_identifications(session_id=session_id)]


@router.get("/identifications/{identification_id}", response_model=IdentificationOut, responses=answers(404, 422, 503))
def get_identification(identification_id: Id, store: StoreDep) -> dict[str, Any]:
    """One identification: ``running``, ``done`` (with its result), ``refused`` or ``failed`` (with the reason)."""
    return store.queries.get_identification(identification_id).to_dict()


@router.post(
    "/identifications/{identification_id}/accept",
    responses=answers(*WRITE, 404, 409, 503, 507),
    dependencies=[Depends(require_writable)],
)
def accept_identification(identification_id: Id, store: StoreDep, identification: IdentificationDep) -> dict[str, Any]:
    """Make the identified model the subject's (a new model version; the previous ones stay)."""
    model = identification.accept(identification_id)
    return {"model": model.to_dict(), "subject": subject_out(store.queries.get_subject(model.subject_id))}


@router.get("/subjects/{subject_id}/models", response_model=list[SubjectModelOut], responses=answers(404, 422, 503))
def list_models(subject_id: Id, store: StoreDep) -> list[dict[str, Any]]:
    """Every version of the subject's model with its provenance, oldest first (the last is current)."""
    return model_versions(store, subject_id)


@router.get("/subjects/{subject_id}/passive-dynamics", responses=answers(404, 422, 503))
def get_passive_dynamics(subject_id: Id, store: StoreDep) -> dict[str, Any]:
    """R2, K, B and the reflex threshold of the subject's pendulum tests over time."""
    return passive_dynamics(store, subject_id)
