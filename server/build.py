"""From a validated request to what a session runs: subject, controller, trajectory, limits.

Pydantic has already checked each field on its own; the checks here need several fields
or the subject (a trajectory must stay inside the subject's range of motion, a gain
limit's min must not exceed its max, the initial gains must lie inside the limits).
Every refusal is a 422 whose ``loc`` names the field (see :mod:`server.errors`).

When :func:`~control_core.trajectories.check_trajectory` refuses a trajectory it says
when and by how much, not which parameter: :func:`_blame` names the parameter a
therapist would change (e.g. ``amplitude_rad`` of a sine whose centre is inside the
range of motion, ``period_s`` when the speed is too high).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from control_core.actuators.registry import backend_names
from control_core.controllers import GainLimits, controller_preset
from control_core.runtime.runner import RunConfig
from control_core.safety import SafetyLimits
from control_core.subject import PlantParams, SubjectParams
from control_core.trajectories import (
    TRAJECTORY_KINDS,
    BaseTrajectory,
    FadeIn,
    TrajectoryLimitError,
    check_trajectory,
    make_trajectory,
    trajectory_dict,
)
from control_core.validation import ParameterError
from control_core.wearer import WEARER_PRESETS
from server.errors import domain_errors, field_error
from server.schemas.common import set_fields
from server.schemas.sessions import GainLimitsBody, SafetyBody, SessionStart, TrajectoryBody

PERIOD_S = 0.001
"""Control period of every session (1 kHz)."""

SIMULATED_BACKENDS = frozenset({"sim", "can-emulated"})


@dataclass(frozen=True)
class SessionPlan:
    """Everything needed to build the runner and the session row.

    Attributes:
        subject: The subject's parameters (overrides applied).
        run_config: What the runner runs.
        backend: Actuator backend name.
        initial_angle_rad: Start angle of a simulated leg (None for hardware).
        config_json: The configuration stored with the session.
    """

    subject: SubjectParams
    run_config: RunConfig
    backend: str
    initial_angle_rad: float | None
    config_json: dict[str, Any]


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


def resting_angle_rad(plant: PlantParams) -> float:
    """Angle where gravity and passive stiffness balance (the relaxed, seated leg).

    Solves ``tau_g cos(q) + K (q - q_r) = 0`` on [-pi, 0] by bisection.
    """

    def net(q: float) -> float:
        return -plant.gravity_torque_nm * math.cos(q) - plant.stiffness_nm_rad * (q - plant.rest_angle_rad)

    lo, hi = -math.pi, 0.0
    if net(lo) * net(hi) > 0:
        return -math.pi / 2
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if net(lo) * net(mid) <= 0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def merge_gain_limits(base: GainLimits, body: GainLimitsBody | None, *loc: str) -> GainLimits:
    """``base`` with the fields the client gave; min > max answers 422 at ``loc + <gain>_min``."""
    changes = set_fields(body) if body is not None else {}
    with domain_errors(*loc):
        return replace(base, **changes) if changes else base


def merge_safety(base: SafetyLimits, body: SafetyBody | None, subject: SubjectParams, *loc: str) -> SafetyLimits:
    """``base`` with the fields the client gave, the range of motion within the subject's.

    A range of motion given in the request is intersected with the subject's: it can
    narrow it, never widen it (a wider value, e.g. the generic preset sent by a form,
    is replaced by the subject's own bound). An empty intersection answers 422.
    """
    changes = set_fields(body) if body is not None else {}
    if "rom_min_rad" in changes:
        changes["rom_min_rad"] = max(float(changes["rom_min_rad"]), subject.rom_min_rad)
    if "rom_max_rad" in changes:
        changes["rom_max_rad"] = min(float(changes["rom_max_rad"]), subject.rom_max_rad)
    low = changes.get("rom_min_rad", base.rom_min_rad)
    high = changes.get("rom_max_rad", base.rom_max_rad)
    if not low < high:
        name = "rom_min_rad" if "rom_min_rad" in changes else "rom_max_rad"
        raise field_error(
            (*loc, name),
            f"leaves no range of motion within the subject's "
            f"[{subject.rom_min_rad:.3f}, {subject.rom_max_rad:.3f}] rad",
        )
    with domain_errors(*loc):
        return replace(base, **changes) if changes else base


def default_safety(subject: SubjectParams) -> SafetyLimits:
    """The supervisor defaults with the subject's range of motion."""
    return SafetyLimits(rom_min_rad=subject.rom_min_rad, rom_max_rad=subject.rom_max_rad)


def build_trajectory(body: TrajectoryBody, loc: tuple[str, ...] = ("body", "trajectory")) -> BaseTrajectory:
    """The trajectory of a request (parameters of another kind answer 422 at ``loc + name``)."""
    params = set_fields(body)
    kind = str(params.pop("kind", body.kind))
    allowed = {f.name for f in fields(TRAJECTORY_KINDS[kind])} - {"kind"}
    for name in params:
        if name not in allowed:
            raise field_error((*loc, name), f"is not a parameter of a {kind!r} trajectory")
    with domain_errors(*loc):
        return make_trajectory(kind, **params)


def _blame(traj: BaseTrajectory, err: TrajectoryLimitError, rom: tuple[float, float]) -> str:
    """The trajectory parameter to name for a limit error (see the module docstring)."""
    lo, hi = rom
    speed = "velocity" in err.reason
    kind = traj.kind
    if kind in ("sine", "safety_step"):
        if kind == "safety_step" and err.t_s >= traj.switch_time_s and not speed:  # type: ignore[union-attr]
            return "final_rad"
        if speed:
            return "period_s"
        return "amplitude_rad" if lo <= traj.centre_rad <= hi else "centre_rad"  # type: ignore[union-attr]
    if kind == "hold":
        return "angle_rad"
    if speed:
        return "move_time_s"
    return "start_rad" if not lo <= traj.start_rad <= hi else "end_rad"  # type: ignore[union-attr]


def check_against_limits(
    traj: BaseTrajectory,
    rom: tuple[float, float],
    velocity_limit_rad_s: float,
    loc: tuple[str, ...] = ("body", "trajectory"),
) -> None:
    """Refuse a trajectory leaving ``rom`` or too fast: 422 naming the parameter."""
    try:
        check_trajectory(traj, rom[0], rom[1], velocity_limit_rad_s)
    except TrajectoryLimitError as exc:
        raise field_error((*loc, _blame(traj, exc, rom)), exc.reason, exc.value) from None


def plan_session(body: SessionStart, subject: SubjectParams, default_backend: str) -> SessionPlan:
    """Check a start request against the subject and build the run configuration.

    Raises:
        RequestValidationError: A field is refused (loc names it).
    """
    backend = body.backend or default_backend
    if backend not in backend_names():
        raise field_error(("body", "backend"), f"unknown backend {backend!r}; known: {', '.join(backend_names())}")
    c = body.controller
    with domain_errors("body", "controller"):
        base = controller_preset(c.kind, c.preset)
    limits = merge_gain_limits(base.gain_limits, c.gain_limits, "body", "controller", "gain_limits")
    rates = set_fields(c.adaptation)
    gains = {k: v for k, v in set_fields(c).items() if k in ("kp", "ki", "kd", "h_s", "force_limit_nm")}
    with domain_errors("body", "controller"):
        adaptation = replace(base.adaptation, **rates) if rates else base.adaptation
        controller = replace(
            base, **gains, adaptation=adaptation, gain_limits=limits, torque_limit_nm=subject.torque_limit_nm
        )
    safety = merge_safety(default_safety(subject), body.safety, subject, "body", "safety")
    traj = build_trajectory(body.trajectory)
    rom = (safety.rom_min_rad, safety.rom_max_rad)
    velocity_limit = min(subject.velocity_limit_rad_s, safety.velocity_limit_rad_s)
    check_against_limits(traj, rom, velocity_limit)
    initial = resting_angle_rad(subject.plant()) if backend in SIMULATED_BACKENDS else None
    if initial is not None and rom[0] <= initial <= rom[1]:
        try:
            check_trajectory(FadeIn(traj, initial, body.fade_in_s), rom[0], rom[1], velocity_limit)
        except TrajectoryLimitError as exc:
            raise field_error(("body", "fade_in_s"), f"the fade-in from the leg's angle {exc.reason}") from None
    wearer = WEARER_PRESETS[body.wearer] if backend in SIMULATED_BACKENDS else None
    run_config = RunConfig(
        controller=controller,
        trajectory=traj,
        safety=safety,
        period_s=PERIOD_S,
        fade_in_s=body.fade_in_s,
        wearer=wearer,
    )
    config_json = {
        "subject": subject.to_dict(),
        "controller": asdict(controller),
        "trajectory": trajectory_dict(traj),
        "safety": asdict(safety),
        "backend": backend,
        "wearer": body.wearer,
        "fade_in_s": body.fade_in_s,
        "period_s": PERIOD_S,
        "initial_angle_rad": initial,
    }
    return SessionPlan(subject, run_config, backend, initial, config_json)
