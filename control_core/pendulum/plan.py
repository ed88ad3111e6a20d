"""Planning a pendulum-test session: from plain values to a checked :class:`RunPlan`.

The counterpart of :func:`control_core.planner.plan_run` for the pendulum test. It
checks the protocol against the subject and the actuator and sets the supervisor up
for the swing:

- the start angle must lie inside the subject's range of motion (the lift stays in
  it), at least :data:`MIN_LIFT_RAD` above the leg's resting angle (a smaller drop
  gives no measurable swing), and it must be holdable: the model's static torque there
  at most 80 % of the session's torque limit
  (:func:`~control_core.pendulum.protocol.feasible_start_angle_rad` names the highest
  angle that is);
- during the test the supervisor's range of motion is the protocol's swing range
  below (a relaxed leg swings well past where it hangs, beyond the range the exercises
  use) and the smaller of the swing's and the subject's upper bound above (no
  hyperextension), and its velocity limit the protocol's swing speed; every other
  check (tracking error, feedback, deadlines, e-stop) stays as for any session.

Refusals are :class:`~control_core.validation.ParameterError` naming the request field
(``start_angle_rad``, ``trials``..., ``backend``, ``wearer``, ``safety.<name>``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, replace
from typing import Any

from control_core.actuators.registry import SIMULATED_BACKENDS
from control_core.angles import angle_text, angle_words
from control_core.contract import PERIOD_S
from control_core.pendulum.protocol import PendulumProtocol, feasible_start_angle_rad
from control_core.planner import (
    RunPlan,
    check_backend_and_wearer,
    default_safety,
    merge_safety,
    session_torque_limit_nm,
)
from control_core.plant import resting_angle_rad
from control_core.runtime.config import PENDULUM_KIND, PendulumRun, RunConfig
from control_core.safety import SafetyLimits
from control_core.subject import SubjectParams
from control_core.validation import ParameterError
from control_core.wearer import WEARER_PRESETS, wearer_reflex
from control_core.wind_down import WindDownParams

MIN_LIFT_RAD = 0.3
"""Smallest drop from the start angle to the resting angle accepted."""

HOLD_FRACTION = 0.8
"""Largest share of the torque limit the hold at the start angle may need."""


def pendulum_protocol(values: Mapping[str, Any]) -> PendulumProtocol:
    """A protocol from plain values (unknown names refused, the field named)."""
    known = set(PendulumProtocol.__dataclass_fields__)
    for name in values:
        if name not in known:
            raise ParameterError(name, "is not a pendulum-test parameter")
    return PendulumProtocol(**dict(values))


def swing_safety(protocol: PendulumProtocol, limits: SafetyLimits, subject: SubjectParams) -> SafetyLimits:
    """``limits`` set up for the swing (see the module docstring)."""
    swing = protocol.safety_limits(limits)
    return replace(swing, rom_max_rad=min(protocol.swing_max_rad, subject.rom_max_rad))


def check_start_angle(protocol: PendulumProtocol, subject: SubjectParams, torque_limit_nm: float) -> None:
    """Refuse a start angle outside the subject's range, too low or too heavy to hold."""
    q0 = protocol.start_angle_rad
    lo, hi = subject.rom_min_rad, subject.rom_max_rad
    if not lo <= q0 <= hi:
        raise ParameterError(
            "start_angle_rad",
            f"{angle_text(q0)} is outside the patient's range of motion, {angle_words(hi)} to {angle_words(lo)}",
        )
    plant = subject.plant()
    rest = resting_angle_rad(plant)
    if q0 - rest < MIN_LIFT_RAD:
        raise ParameterError(
            "start_angle_rad",
            f"{angle_text(q0)} is only {math.degrees(q0 - rest):.0f}° above the leg's resting angle, "
            f"{angle_words(rest)}: a swing needs a lift of at least {math.degrees(MIN_LIFT_RAD):.0f}°",
        )
    try:
        highest = feasible_start_angle_rad(
            protocol,
            plant.gravity_torque_nm,
            plant.stiffness_nm_rad,
            plant.rest_angle_rad,
            torque_limit_nm,
            max_fraction=HOLD_FRACTION,
        )
    except ParameterError as exc:
        raise ParameterError("start_angle_rad", exc.reason) from None
    if highest < q0 - 1e-9:
        raise ParameterError(
            "start_angle_rad",
            f"holding the leg at {angle_text(q0)} needs more than {HOLD_FRACTION:.0%} of the torque limit "
            f"{torque_limit_nm:g} N m; the straightest start that can be held is {angle_text(highest)}",
        )


def plan_pendulum(
    subject: SubjectParams,
    protocol: PendulumProtocol,
    *,
    safety: Mapping[str, Any] | None = None,
    backend: str = "sim",
    wearer: str = "relaxed",
    actuator_torque_limit_nm: float | None = None,
    period_s: float = PERIOD_S,
) -> RunPlan:
    """Check a pendulum test against the subject and build its run configuration.

    Raises:
        ParameterError: Naming the value to change (see the module docstring).
    """
    check_backend_and_wearer(backend, wearer)
    torque_limit = session_torque_limit_nm(subject, actuator_torque_limit_nm)
    check_start_angle(protocol, subject, torque_limit)
    limits = swing_safety(protocol, merge_safety(default_safety(subject), safety, subject), subject)
    simulated = backend in SIMULATED_BACKENDS
    model = subject.plant()
    initial = resting_angle_rad(model) if simulated else None
    rest = min(max(subject.resting_posture_rad(), limits.rom_min_rad), limits.rom_max_rad)
    reflex = wearer_reflex(wearer) if simulated else None
    run_config = RunConfig(
        safety=limits,
        period_s=period_s,
        wind_down=WindDownParams(rest_angle_rad=rest),
        wearer=WEARER_PRESETS[wearer] if simulated else None,
        pendulum=PendulumRun(protocol, model, torque_limit),
        reflex=reflex,
    )
    config_json = {
        "kind": PENDULUM_KIND,
        "subject": subject.to_dict(),
        "pendulum": protocol.to_dict(),
        "safety": asdict(limits),
        "backend": backend,
        "wearer": wearer,
        "reflex": None if reflex is None else asdict(reflex),
        "torque_limit_nm": torque_limit,
        "torque_limits_nm": {"subject": subject.torque_limit_nm, "actuator": actuator_torque_limit_nm},
        "rest_posture_rad": rest,
        "period_s": period_s,
        "initial_angle_rad": initial,
    }
    return RunPlan(subject, run_config, backend, initial, config_json)
