"""The session the control service runs, and the change of its limits while it runs."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from control_core.controllers import GainLimits
from control_core.planner import RunPlan, merge_gain_limits, merge_safety
from control_core.runtime.interface import Runner
from control_core.safety import SafetyLimits
from control_core.subject import SubjectParams
from control_core.trajectories import BaseTrajectory, TrajectoryLimitError, check_trajectory
from control_core.validation import ParameterError
from sessions.recorder import Recorder

_LIMIT_NAMES = {"velocity": "velocity_limit_rad_s", "rom_min": "rom_min_rad", "rom_max": "rom_max_rad"}


@dataclass
class ActiveSession:
    """The session the service runs (or ran last)."""

    id: int
    runner: Runner
    recorder: Recorder
    subject: SubjectParams
    plan: RunPlan
    gain_limits: GainLimits | None
    trajectory: BaseTrajectory | None


def check_running_trajectory(active: ActiveSession, safety: SafetyLimits) -> None:
    """Refuse new limits that the running trajectory would break (ParameterError at ``safety.<limit>``)."""
    velocity = min(active.subject.velocity_limit_rad_s, safety.velocity_limit_rad_s)
    assert active.trajectory is not None
    try:
        check_trajectory(active.trajectory, safety.rom_min_rad, safety.rom_max_rad, velocity)
    except TrajectoryLimitError as exc:
        name = _LIMIT_NAMES.get(exc.limit, "rom_min_rad")
        raise ParameterError(f"safety.{name}", f"the running trajectory {exc.reason}") from None


def apply_limits(
    active: ActiveSession, gain_limits: Mapping[str, float] | None, safety_changes: Mapping[str, Any] | None
) -> dict[str, Any]:
    """Check both parts of a limits change (the fields given), then apply them to the running session; the answer.

    Raises:
        ParameterError: A limit is refused (its field, e.g. ``safety.velocity_limit_rad_s``).
    """
    session_id = active.id
    runner = active.runner
    # Both parts are checked before either is applied: a refused request changes nothing.
    limits = safety = None
    if gain_limits is not None and active.gain_limits is not None:
        limits = merge_gain_limits(active.gain_limits, gain_limits)
    if safety_changes is not None:
        safety = merge_safety(runner.safety_limits, safety_changes, active.subject)
    if safety is not None:
        check_running_trajectory(active, safety)
    answer: dict[str, Any] = {"id": session_id}
    if limits is not None:
        runner.update_gain_limits(limits)
        active.gain_limits = limits
        answer["gain_limits"] = limits
    if safety is not None:
        runner.update_safety_limits(safety)
        answer["safety"] = safety
    return answer
