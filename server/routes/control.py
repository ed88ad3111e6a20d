"""Live control state: status, e-stop, presets and the trajectory preview."""

from __future__ import annotations

import time
from dataclasses import asdict, replace
from typing import Annotated, Any, ClassVar

import numpy as np
from fastapi import APIRouter, Query, Request, status
from pydantic import ConfigDict, Field

from control_core.actuators.registry import backend_names
from control_core.assistance import subject_assistance_need
from control_core.contract import contract_description
from control_core.controllers import CONTROLLER_PRESETS
from control_core.planner import check_trajectory_fits
from control_core.safety import SafetyLimits
from control_core.subject import SUBJECT_PRESETS, TYPICAL_ADULT
from control_core.trajectories import TRAJECTORY_KINDS, TrajectoryLimitError
from control_core.wearer import WEARER_PRESETS
from server.build import request_trajectory, subject_params
from server.deps import ServiceDep, SettingsDep, StoreDep
from server.errors import WRITE, answers
from server.schemas.common import MAX_ID
from server.schemas.sessions import StopAnswer, TrajectoryBody
from server.schemas.status import StatusOut
from sessions.wording import vocabulary as session_vocabulary

router = APIRouter(prefix="/api", tags=["control"])


@router.get("/status", response_model=StatusOut)
async def get_status(request: Request, service: ServiceDep, settings: SettingsDep) -> dict[str, Any]:
    """The live state: angles, torque, gains, flags, RMSE, loop timing (about 1 s old)."""
    out = service.live_state()
    active = service.active
    out["timing"] = service.timing
    out["backend"] = active.plan.backend if active is not None else settings.backend
    viewer = request.app.state.viewer
    out["viewer"] = viewer.info if viewer is not None else {"enabled": False}
    out["read_only"] = settings.read_only
    return out


@router.post("/estop", status_code=status.HTTP_202_ACCEPTED, response_model=StopAnswer, responses=answers(*WRITE))
async def estop(service: ServiceDep) -> StopAnswer:
    """Emergency stop: always accepted, idempotent, acts at the loop's next tick."""
    accepted_wall_time = time.time()
    session_id = service.estop()
    return StopAnswer(id=session_id, state=service.state(), accepted_wall_time=accepted_wall_time)


@router.get("/contract")
async def contract() -> dict[str, Any]:
    """The sample row (fields, units, descriptions), its flag bits, event kinds and outcomes."""
    return contract_description()


@router.get("/vocabulary")
async def vocabulary() -> dict[str, Any]:
    """The words of every surface: session endings (title, short), live states, control laws, exercises, sides."""
    return session_vocabulary()


@router.get("/presets")
async def presets() -> dict[str, Any]:
    """Controller, subject, trajectory and safety defaults, and the backends."""
    return {
        "controllers": {name: asdict(p) for name, p in CONTROLLER_PRESETS.items()},
        "subjects": {name: s.to_dict() for name, s in SUBJECT_PRESETS.items()},
        "trajectories": {kind: asdict(cls()) for kind, cls in TRAJECTORY_KINDS.items()},
        "safety": asdict(SafetyLimits()),
        "backends": backend_names(),
        "wearers": list(WEARER_PRESETS),
    }


class PreviewQuery(TrajectoryBody):
    """Query of the preview: a trajectory, optionally a subject, and the number of points."""

    model_config = ConfigDict(extra="ignore")
    numbers_from_text: ClassVar[bool] = True

    subject_id: int | None = Field(None, ge=1, le=MAX_ID)
    points: int = Field(500, ge=2, le=20000)
    force_limit_nm: float | None = Field(
        None, gt=0.0, le=1000.0, description="The law's largest assistance torque F (proxy laws); none: torque limit"
    )


@router.get("/trajectories/preview", responses=answers(404, 422, 503))
def preview(store: StoreDep, service: ServiceDep, query: Annotated[PreviewQuery, Query()]) -> dict[str, Any]:
    """The planned desired angle, and whether it fits the subject's limits.

    422 for parameters that are not valid at all; ``ok: false`` with the field and the
    reason when the trajectory is valid but leaves the range of motion or is too fast.
    The fade-in from the leg's angle at start is not included. ``assistance`` says
    whether the assistance (``force_limit_nm``, within the session's torque limit: the
    subject's and the default backend's) can move the subject's leg along it
    (:mod:`control_core.assistance`).
    """
    given = query.model_dump(exclude_unset=True, exclude={"subject_id", "points", "force_limit_nm"})
    traj = request_trajectory(TrajectoryBody.model_validate(given), "query")
    if query.subject_id is not None:
        record = store.queries.get_subject(query.subject_id)
        subject = subject_params(record.code, record.body_mass_kg, record.height_m, record.plant_overrides)
    else:
        subject = replace(TYPICAL_ADULT, code="preview")
    t = np.linspace(0.0, traj.duration_s, query.points)
    error = None
    try:
        check_trajectory_fits(traj, (subject.rom_min_rad, subject.rom_max_rad), subject.velocity_limit_rad_s)
    except TrajectoryLimitError as exc:
        error = {"field": exc.field.split(".")[-1], "reason": exc.reason}
    return {
        "kind": traj.kind,
        "t_s": t.tolist(),
        "q_des_rad": [traj.position(float(x)) for x in t],
        "rom_min_rad": subject.rom_min_rad,
        "rom_max_rad": subject.rom_max_rad,
        "velocity_limit_rad_s": subject.velocity_limit_rad_s,
        "ok": error is None,
        "error": error,
        "assistance": subject_assistance_need(
            subject, traj, query.force_limit_nm, service.torque_capacity_nm(subject)
        ).to_dict(),
    }
