"""From plain values to what a session runs: the one place a run is planned.

The server (a request body), ``orthosis simulate`` (command-line options) and the tests
all give the same plain values: a subject, a law with its preset and changes, a
trajectory kind with its parameters, safety-limit changes, a backend, a wearer preset and
a fade-in. :func:`plan_run` checks them together and returns a :class:`RunPlan`.

Every refusal is a :class:`~control_core.validation.ParameterError` whose ``field`` is
the dotted path of the value to change, in the shape of a session request
(``controller.gain_limits.kp_min``, ``trajectory.amplitude_rad``, ``safety.rom_max_rad``,
``fade_in_s``, ``backend``). When a trajectory leaves the range of motion or is too
fast, :func:`blame_trajectory` names the parameter a therapist would change (e.g.
``amplitude_rad`` of a sine whose centre is inside the range, ``period_s`` when the
speed is too high), from what the check reports as data (:attr:`TrajectoryLimitError.limit`).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from control_core.actuators.registry import SIMULATED_BACKENDS, backend_names
from control_core.contract import PERIOD_S
from control_core.controllers import ControllerParams, GainLimits, controller_preset
from control_core.plant import resting_angle_rad
from control_core.runtime.config import RunConfig
from control_core.safety import SafetyLimits, held_command_acceleration_rad_s2
from control_core.subject import SubjectParams
from control_core.trajectories import (
    TRAJECTORY_KINDS,
    BaseTrajectory,
    FadeIn,
    TrajectoryLimitError,
    check_trajectory,
    make_trajectory,
    trajectory_dict,
)
from control_core.validation import ParameterError, prefixed
from control_core.wearer import WEARER_PRESETS, wearer_reflex
from control_core.wind_down import WindDownParams

"""Control period of every session (1 kHz)."""

GAIN_FIELDS = ("kp", "ki", "kd", "h_s", "force_limit_nm")
"""Controller fields a plan may change besides the adaptation rates and gain limits."""


@contextmanager
def under(prefix: str) -> Iterator[None]:
    """Re-raise a ParameterError raised inside the block with ``prefix`` before its field."""
    try:
        yield
    except TrajectoryLimitError:
        raise
    except ParameterError as exc:
        raise prefixed(prefix, exc) from None


@dataclass(frozen=True)
class RunPlan:
    """A checked plan: the run configuration and what the session record keeps of it.

    Attributes:
        subject: The subject's parameters (overrides applied).
        run_config: What the runner runs.
        backend: Actuator backend name.
        initial_angle_rad: Start angle of a simulated leg (its resting angle); None for
            hardware, which starts where the leg is.
        config_json: The configuration stored with the session (plain JSON).
    """

    subject: SubjectParams
    run_config: RunConfig
    backend: str
    initial_angle_rad: float | None
    config_json: dict[str, Any]


def build_controller(
    kind: str,
    preset: str = "default",
    *,
    changes: Mapping[str, float] | None = None,
    adaptation: Mapping[str, float] | None = None,
    gain_limits: Mapping[str, float] | None = None,
    torque_limit_nm: float | None = None,
) -> ControllerParams:
    """A law from its preset with some values changed.

    Args:
        kind: ``pid``, ``apid``, ``psmc`` or ``apsmc``.
        preset: ``default`` or ``paper``.
        changes: New values of :data:`GAIN_FIELDS`.
        adaptation: New adaptation rates per gain (``kp``, ``ki``, ``kd``).
        gain_limits: New gain-limit fields (``kp_min``, ..., ``kd_rate_max_per_s``).
        torque_limit_nm: The output clamp (the actuator limit); the preset's when None.

    Raises:
        ParameterError: Under ``controller.``: an unknown kind or preset, a value out of
            its domain, initial gains outside the gain limits.
    """
    with under("controller"):
        base = controller_preset(kind, preset)
        unknown = sorted(set(changes or {}) - set(GAIN_FIELDS))
        if unknown:
            raise ParameterError(unknown[0], "is not a controller parameter")
        limits = merge_gain_limits(base.gain_limits, gain_limits)
        rates = replace(base.adaptation, **dict(adaptation)) if adaptation else base.adaptation
        values: dict[str, Any] = dict(changes or {})
        if torque_limit_nm is not None:
            values["torque_limit_nm"] = torque_limit_nm
        return replace(base, **values, adaptation=rates, gain_limits=limits)


def merge_gain_limits(base: GainLimits, changes: Mapping[str, float] | None) -> GainLimits:
    """``base`` with some fields changed (a min above its max raises, under ``gain_limits.``)."""
    if not changes:
        return base
    with under("gain_limits"):
        unknown = sorted(set(changes) - {f.name for f in fields(GainLimits)})
        if unknown:
            raise ParameterError(unknown[0], "is not a gain limit")
        return replace(base, **dict(changes))


def default_safety(subject: SubjectParams) -> SafetyLimits:
    """The supervisor defaults with the subject's range of motion and the stall budget of their leg."""
    plant = subject.plant()
    acceleration = held_command_acceleration_rad_s2(
        inertia_kgm2=plant.inertia_kgm2,
        torque_limit_nm=subject.torque_limit_nm,
        gravity_torque_nm=plant.gravity_torque_nm,
        coulomb_nm=plant.coulomb_nm,
        stiffness_nm_rad=plant.stiffness_nm_rad,
        rom_span_rad=subject.rom_max_rad - subject.rom_min_rad,
    )
    return SafetyLimits(
        rom_min_rad=subject.rom_min_rad, rom_max_rad=subject.rom_max_rad, stall_acceleration_rad_s2=acceleration
    )


def merge_safety(base: SafetyLimits, changes: Mapping[str, Any] | None, subject: SubjectParams) -> SafetyLimits:
    """``base`` with some fields changed, the range of motion within the subject's.

    A range of motion given here is intersected with the subject's: it can narrow it,
    never widen it (a wider value, e.g. the generic preset sent by a form, is replaced
    by the subject's own bound). An empty intersection is refused.

    Raises:
        ParameterError: Under ``safety.``.
    """
    values = dict(changes or {})
    with under("safety"):
        unknown = sorted(set(values) - {f.name for f in fields(SafetyLimits)})
        if unknown:
            raise ParameterError(unknown[0], "is not a safety limit")
        if "rom_min_rad" in values:
            values["rom_min_rad"] = max(float(values["rom_min_rad"]), subject.rom_min_rad)
        if "rom_max_rad" in values:
            values["rom_max_rad"] = min(float(values["rom_max_rad"]), subject.rom_max_rad)
        low = values.get("rom_min_rad", base.rom_min_rad)
        high = values.get("rom_max_rad", base.rom_max_rad)
        if not low < high:
            name = "rom_min_rad" if "rom_min_rad" in values else "rom_max_rad"
            raise ParameterError(
                name,
                f"leaves no range of motion within the subject's "
                f"[{subject.rom_min_rad:.3f}, {subject.rom_max_rad:.3f}] rad",
            )
        return replace(base, **values) if values else base


def build_trajectory(kind: str, params: Mapping[str, Any] | None = None) -> BaseTrajectory:
    """A trajectory of ``kind`` (parameters of another kind are refused, naming them).

    Raises:
        ParameterError: Under ``trajectory.``.
    """
    values = {k: v for k, v in dict(params or {}).items() if k != "kind"}
    with under("trajectory"):
        cls = TRAJECTORY_KINDS.get(kind)
        if cls is None:
            raise ParameterError("kind", f"unknown trajectory {kind!r}; known: {', '.join(TRAJECTORY_KINDS)}")
        allowed = {f.name for f in fields(cls)} - {"kind"}
        for name in values:
            if name not in allowed:
                raise ParameterError(name, f"is not a parameter of a {kind!r} trajectory")
        return make_trajectory(kind, **values)


def blame_trajectory(traj: BaseTrajectory, err: TrajectoryLimitError, rom: tuple[float, float]) -> str:
    """The trajectory parameter to name for a limit error (see the module docstring)."""
    lo, hi = rom
    speed = err.limit == "velocity"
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


def check_trajectory_fits(traj: BaseTrajectory, rom: tuple[float, float], velocity_limit_rad_s: float) -> None:
    """Refuse a trajectory leaving ``rom`` or too fast, naming the parameter to change.

    Raises:
        TrajectoryLimitError: With field ``trajectory.<parameter>``.
    """
    try:
        check_trajectory(traj, rom[0], rom[1], velocity_limit_rad_s)
    except TrajectoryLimitError as exc:
        field = f"trajectory.{blame_trajectory(traj, exc, rom)}"
        raise TrajectoryLimitError(field, exc.reason, exc.limit, exc.t_s, exc.value) from None


def check_backend_and_wearer(backend: str, wearer: str) -> None:
    """Refuse an unknown backend or wearer preset (fields ``backend``, ``wearer``)."""
    if backend not in backend_names():
        raise ParameterError("backend", f"unknown backend {backend!r}; known: {', '.join(backend_names())}")
    if wearer not in WEARER_PRESETS:
        raise ParameterError("wearer", f"unknown wearer {wearer!r}; known: {', '.join(WEARER_PRESETS)}")


def session_torque_limit_nm(subject: SubjectParams, actuator_torque_limit_nm: float | None) -> float:
    """The smaller of the subject's and the actuator's torque limits."""
    if actuator_torque_limit_nm is None:
        return subject.torque_limit_nm
    return min(subject.torque_limit_nm, actuator_torque_limit_nm)


def _check_fade_in(
    trajectory: BaseTrajectory,
    initial_angle_rad: float | None,
    fade_in_s: float,
    rom: tuple[float, float],
    velocity_limit_rad_s: float,
) -> None:
    """Check the fade-in from a simulated leg's starting angle (a real leg's is measured at start)."""
    with under("fade_in_s"):
        faded = FadeIn(trajectory, initial_angle_rad if initial_angle_rad is not None else 0.0, fade_in_s)
    if initial_angle_rad is not None and rom[0] <= initial_angle_rad <= rom[1]:
        try:
            check_trajectory(faded, rom[0], rom[1], velocity_limit_rad_s)
        except TrajectoryLimitError as exc:
            raise ParameterError("fade_in_s", f"the fade-in from the leg's angle {exc.reason}") from None


def plan_run(
    subject: SubjectParams,
    controller: ControllerParams,
    trajectory: BaseTrajectory,
    *,
    safety: Mapping[str, Any] | None = None,
    backend: str = "sim",
    wearer: str = "relaxed",
    fade_in_s: float = 1.0,
    authority_fade_s: float = 0.25,
    period_s: float = PERIOD_S,
    actuator_torque_limit_nm: float | None = None,
) -> RunPlan:
    """Check a session's parts against the subject and build its run configuration.

    The torque limit is the smaller of the subject's and the actuator's
    (``actuator_torque_limit_nm``: what the motor can deliver at the joint); the
    controller's output is clamped to it and the session's configuration says which
    limit applies. A simulated leg starts at its resting angle, so the fade-in from there
    is checked too.

    Raises:
        ParameterError: Naming the value to change (see the module docstring).
    """
    check_backend_and_wearer(backend, wearer)
    torque_limit = session_torque_limit_nm(subject, actuator_torque_limit_nm)
    with under("controller"):
        controller = replace(controller, torque_limit_nm=torque_limit)
    limits = merge_safety(default_safety(subject), safety, subject)
    rom = (limits.rom_min_rad, limits.rom_max_rad)
    velocity_limit = min(subject.velocity_limit_rad_s, limits.velocity_limit_rad_s)
    check_trajectory_fits(trajectory, rom, velocity_limit)
    simulated = backend in SIMULATED_BACKENDS
    initial = resting_angle_rad(subject.plant()) if simulated else None
    _check_fade_in(trajectory, initial, fade_in_s, rom, velocity_limit)
    rest = min(max(subject.resting_posture_rad(), rom[0]), rom[1])
    run_config = RunConfig(
        controller=controller,
        trajectory=trajectory,
        safety=limits,
        period_s=period_s,
        fade_in_s=fade_in_s,
        authority_fade_s=authority_fade_s,
        wind_down=WindDownParams(rest_angle_rad=rest),
        wearer=WEARER_PRESETS[wearer] if simulated else None,
        reflex=wearer_reflex(wearer) if simulated else None,
    )
    config_json = {
        "subject": subject.to_dict(),
        "controller": asdict(controller),
        "trajectory": trajectory_dict(trajectory),
        "safety": asdict(limits),
        "backend": backend,
        "wearer": wearer,
        "reflex": None if run_config.reflex is None else asdict(run_config.reflex),
        "fade_in_s": fade_in_s,
        "authority_fade_s": authority_fade_s,
        "torque_limit_nm": torque_limit,
        "torque_limits_nm": {"subject": subject.torque_limit_nm, "actuator": actuator_torque_limit_nm},
        "rest_posture_rad": rest,
        "period_s": period_s,
        "initial_angle_rad": initial,
    }
    return RunPlan(subject, run_config, backend, initial, config_json)
