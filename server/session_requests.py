"""Requests to the control service: a start, a pendulum test, a change of limits, as the API takes them.

The service (:mod:`sessions.control.service`) takes plain values and a way to plan the
run; this module gives it the plan of a checked request (:mod:`server.build`) and turns
what the domain refuses with a field (:class:`~control_core.validation.ParameterError`)
into a 422 naming ``body.<field>``. Its conflicts (409) and unavailability (503) go
through as they are (:mod:`server.errors`).
"""

from __future__ import annotations

from typing import Any

from control_core.planner import RunPlan
from control_core.subject import SubjectParams
from server.build import plan_session, plan_test, request_errors
from server.schemas.common import set_fields
from server.schemas.pendulum import PendulumStart
from server.schemas.sessions import LimitsPatch, SessionStart
from sessions.control.service import ControlService
from sessions.models import SessionInfo


def start_session(
    service: ControlService, body: SessionStart, *, protocol: dict[str, Any] | None = None
) -> SessionInfo:
    """Start the session ``body`` asks for; returns its row.

    The session's configuration keeps the request as given (``request``, without the
    patient: what "repeat" starts again) and, when it came from a protocol, that
    protocol's id and name (``protocol``).
    """

    def plan_for(subject: SubjectParams, backend: str, capacity_nm: float) -> RunPlan:
        plan = plan_session(body, subject, backend, capacity_nm)
        plan.config_json["request"] = body.model_dump(mode="json", exclude={"subject_id"}, exclude_unset=True)
        if protocol is not None:
            plan.config_json["protocol"] = protocol
        return plan

    with request_errors("body"):
        return service.start(body.subject_id, body.backend, plan_for)


def start_pendulum(service: ControlService, body: PendulumStart) -> SessionInfo:
    """Start the pendulum test ``body`` asks for; returns its row."""

    def plan_for(subject: SubjectParams, backend: str, capacity_nm: float) -> RunPlan:
        return plan_test(body, subject, backend, capacity_nm)

    with request_errors("body"):
        return service.start(body.subject_id, body.backend, plan_for)


def update_limits(service: ControlService, session_id: int, body: LimitsPatch) -> dict[str, Any]:
    """Change the limits ``body`` gives of the running session; the answer."""
    gain_limits = set_fields(body.gain_limits) if body.gain_limits is not None else None
    safety = set_fields(body.safety) if body.safety is not None else None
    with request_errors("body"):
        return service.update_limits(session_id, gain_limits, safety)
