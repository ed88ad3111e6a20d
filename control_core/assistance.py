"""Can the chosen assistance move this leg along the exercise? The torque eq. 1 asks for, against the torque allowed.

Along the exercise's desired angle the relaxed leg needs ``tau = J q'' + tau_g cos q +
A tanh(q'/eps) + B q' + K (q - q_r)`` (eq. 1 solved for the actuator's torque, no
effort of the wearer). When its largest value exceeds what the session may give (the
law's largest assistance torque F, and the smaller of the motor's and the subject's
limits), the leg cannot follow: measured at "Moderate (50 %)", a 1 s swing of +-34 deg
ran at 20 deg RMSE with its torque capped at 9 N m, and nothing said so before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from control_core.planner import session_torque_limit_nm
from control_core.plant import PlantParams
from control_core.subject import SubjectParams
from control_core.trajectories import BaseTrajectory

FloatArray = npt.NDArray[np.float64]

STEP_S = 0.002
"""Sampling of the exercise for the torque it needs (acceleration by central differences)."""

MAX_SAMPLES = 20_000
"""At most this many samples (a 40 s exercise at STEP_S; a longer one is sampled coarser)."""


def torque_needed_nm(
    plant: PlantParams, trajectory: BaseTrajectory, step_s: float = STEP_S
) -> tuple[FloatArray, FloatArray]:
    """Times and the actuator torque that moves the relaxed leg along ``trajectory``."""
    n = min(MAX_SAMPLES, max(2, math.ceil(trajectory.duration_s / step_s) + 1))
    t = np.linspace(0.0, trajectory.duration_s, n)
    q = np.array([trajectory.position(float(x)) for x in t])
    v = np.array([trajectory.velocity(float(x)) for x in t])
    a = np.gradient(v, t)
    p = plant
    tau = (
        p.inertia_kgm2 * a
        + p.gravity_torque_nm * np.cos(q)
        + p.coulomb_nm * np.tanh(v / p.coulomb_smoothing_rad_s)
        + p.viscous_nm_s_rad * v
        + p.stiffness_nm_rad * (q - p.rest_angle_rad)
    )
    return t, tau


@dataclass(frozen=True)
class AssistanceNeed:
    """The largest torque the exercise needs and the torque the session may give.

    Attributes:
        needed_nm: Largest magnitude of the torque needed along the exercise.
        at_s: When it is needed (exercise time).
        available_nm: The smaller of the law's largest assistance torque and the torque limit.
    """

    needed_nm: float
    at_s: float
    available_nm: float

    @property
    def enough(self) -> bool:
        return self.needed_nm <= self.available_nm

    def to_dict(self) -> dict[str, float | bool]:
        out: dict[str, float | bool] = {"needed_nm": self.needed_nm, "at_s": self.at_s}
        out.update(available_nm=self.available_nm, enough=self.enough)
        return out


def assistance_need(plant: PlantParams, trajectory: BaseTrajectory, available_nm: float) -> AssistanceNeed:
    """Whether ``available_nm`` can move the leg of ``plant`` along ``trajectory``."""
    t, tau = torque_needed_nm(plant, trajectory)
    k = int(np.argmax(np.abs(tau)))
    return AssistanceNeed(float(abs(tau[k])), float(t[k]), float(available_nm))


def subject_assistance_need(
    subject: SubjectParams,
    trajectory: BaseTrajectory,
    force_limit_nm: float | None,
    actuator_torque_limit_nm: float | None = None,
) -> AssistanceNeed:
    """:func:`assistance_need` for a subject: ``force_limit_nm`` (the law's F) within the session's
    torque limit, the smaller of the subject's and the actuator's (an AK60-6 gives 15 N·m)."""
    session_limit = session_torque_limit_nm(subject, actuator_torque_limit_nm)
    limit = session_limit if force_limit_nm is None else min(force_limit_nm, session_limit)
    return assistance_need(subject.plant(), trajectory, limit)
