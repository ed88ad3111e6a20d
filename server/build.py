"""From a validated request to a checked plan: the request's values handed to the planner.

Pydantic has already checked each field on its own. The checks that need several fields
or the subject run in :mod:`control_core.planner`, whose
:class:`~control_core.validation.ParameterError` names the field by its dotted path in
the request; :func:`request_errors` turns it into the same 422 body pydantic produces,
with ``loc`` = ``("body", *path)`` (see :mod:`server.errors`).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import fields
from typing import Any

from control_core.planner import RunPlan, build_controller, build_trajectory, plan_run
from control_core.subject import SubjectParams
from control_core.trajectories import BaseTrajectory
from control_core.validation import ParameterError
from server.errors import field_error
from server.schemas.common import set_fields
from server.schemas.sessions import SessionStart, TrajectoryBody


@contextmanager
def request_errors(*prefix: str) -> Iterator[None]:
    """Turn a ParameterError raised inside the block into a 422 at ``prefix + its path``."""
    try:
        yield
    except ParameterError as exc:
        value = getattr(exc, "value", None)
        raise field_error((*prefix, *exc.field.split(".")), exc.reason, value) from None


def subject_params(
    code: str, body_mass_kg: float | None, height_m: float | None, overrides: dict[str, Any]
) -> SubjectParams:
    """The subject dataclass of a stored subject (or a request body).

    Raises:
        RequestValidationError: A value out of its domain (loc under ``plant_overrides``
            for override fields).
    """
    known = {f.name for f in fields(SubjectParams)} - {"code", "body_mass_kg", "height_m"}
    for name in overrides:
        if name not in known:
            raise field_error(("body", "plant_overrides", name), "is not a subject parameter")
    try:
        return SubjectParams(code=code, body_mass_kg=body_mass_kg or 0.0, height_m=height_m or 0.0, **overrides)
    except ParameterError as exc:
        head = exc.field.split(".")[0]
        loc = ("body", head) if head in ("code", "body_mass_kg", "height_m") else ("body", "plant_overrides", head)
        if head == "rom":
            loc = ("body", "plant_overrides", "rom_min_rad")
        raise field_error(loc, exc.reason) from None


def request_trajectory(body: TrajectoryBody, *prefix: str) -> BaseTrajectory:
    """The trajectory of a request body (errors at ``prefix + trajectory.<name>``, less the head)."""
    params = set_fields(body)
    kind = str(params.pop("kind", body.kind))
    with request_errors(*prefix):
        try:
            return build_trajectory(kind, params)
        except ParameterError as exc:
            raise ParameterError(exc.field.removeprefix("trajectory."), exc.reason) from None


def plan_session(
    body: SessionStart, subject: SubjectParams, backend: str, actuator_torque_limit_nm: float | None = None
) -> RunPlan:
    """Check a start request against the subject and plan the run on ``backend``.

    Raises:
        RequestValidationError: A field is refused (loc names it).
    """
    c = body.controller
    gains = {k: v for k, v in set_fields(c).items() if k in ("kp", "ki", "kd", "h_s", "force_limit_nm")}
    with request_errors("body"):
        controller = build_controller(
            c.kind,
            c.preset,
            changes=gains,
            adaptation=set_fields(c.adaptation),
            gain_limits=set_fields(c.gain_limits),
        )
    trajectory = request_trajectory(body.trajectory, "body", "trajectory")
    with request_errors("body"):
        return plan_run(
            subject,
            controller,
            trajectory,
            safety=set_fields(body.safety),
            backend=backend,
            wearer=str(body.wearer),
            fade_in_s=body.fade_in_s,
            authority_fade_s=body.authority_fade_s,
            actuator_torque_limit_nm=actuator_torque_limit_nm,
        )
