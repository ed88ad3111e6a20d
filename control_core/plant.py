"""The shank-orthosis plant of paper eq. 1 and the bench's measurement model.

``J q'' = -tau_g cos(q) - A sgn(q') - B q' - K (q - q_r) + tau + tau_h``

Integration is semi-implicit (symplectic) Euler with a fixed number of sub-steps per
control period. sgn(q') is replaced by ``tanh(q'/eps)``, or by a stick-slip (Karnopp)
model where the joint stays at rest while the net applied torque is below the Coulomb
level. The actuator torque is saturated at ``torque_limit_nm`` inside the plant.

The measurement follows the bench: an incremental encoder (the angle quantised to
``2 pi / counts_per_rev``) and a velocity "derived numerically" by backward
difference, optionally low-passed. Controllers see only the measurement.

All functions are pure: state in, state out, no clock and no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from control_core.validation import require_non_negative, require_positive, require_range


@dataclass(frozen=True, slots=True)
class PlantParams:
    """Parameters of paper eq. 1, in SI units.

    ``J q'' = -tau_g cos(q) - A sgn(q') - B q' - K (q - q_r) + tau + tau_h``

    Attributes:
        inertia_kgm2: J, shank plus orthosis about the knee.
        gravity_torque_nm: tau_g, the gravity torque with the shank horizontal.
        coulomb_nm: A, dry friction torque.
        viscous_nm_s_rad: B, viscous friction.
        stiffness_nm_rad: K, passive stiffness about the rest angle.
        rest_angle_rad: q_r, angle of zero passive elastic torque.
        torque_limit_nm: Saturation of the actuator (paper: about 18 N m).
        coulomb_smoothing_rad_s: Velocity scale eps of ``tanh(q'/eps)`` replacing sgn.
        stick_slip: Use a stick-slip (Karnopp) friction model instead of tanh.
        stick_velocity_rad_s: Below this speed the joint sticks when the net torque is
            below the Coulomb level (stick-slip model only).
    """

    inertia_kgm2: float
    gravity_torque_nm: float
    coulomb_nm: float = 0.3
    viscous_nm_s_rad: float = 1.0
    stiffness_nm_rad: float = 3.0
    rest_angle_rad: float = -1.4
    torque_limit_nm: float = 18.0
    coulomb_smoothing_rad_s: float = 0.02
    stick_slip: bool = False
    stick_velocity_rad_s: float = 0.005

    def __post_init__(self) -> None:
        require_positive("inertia_kgm2", self.inertia_kgm2)
        require_non_negative("gravity_torque_nm", self.gravity_torque_nm)
        require_non_negative("coulomb_nm", self.coulomb_nm)
        require_non_negative("viscous_nm_s_rad", self.viscous_nm_s_rad)
        require_non_negative("stiffness_nm_rad", self.stiffness_nm_rad)
        require_range("rest_angle_rad", self.rest_angle_rad, -math.pi, math.pi)
        require_positive("torque_limit_nm", self.torque_limit_nm)
        require_positive("coulomb_smoothing_rad_s", self.coulomb_smoothing_rad_s)
        require_positive("stick_velocity_rad_s", self.stick_velocity_rad_s)

    def paper_symbols(self) -> dict[str, float]:
        """The parameters under the paper's symbols ``J, tau_g, A, B, K, q_r`` (SI)."""
        return {
            "J": self.inertia_kgm2,
            "tau_g": self.gravity_torque_nm,
            "A": self.coulomb_nm,
            "B": self.viscous_nm_s_rad,
            "K": self.stiffness_nm_rad,
            "q_r": self.rest_angle_rad,
        }


class PlantState(NamedTuple):
    """True joint state."""

    angle_rad: float
    velocity_rad_s: float


def plant_acceleration(params: PlantParams, q: float, qd: float, tau_nm: float, tau_h_nm: float) -> float:
    """q'' of eq. 1 with smooth Coulomb friction and saturated actuator torque."""
    limit = params.torque_limit_nm
    tau = limit if tau_nm > limit else (-limit if tau_nm < -limit else tau_nm)
    return (
        -params.gravity_torque_nm * math.cos(q)
        - params.coulomb_nm * math.tanh(qd / params.coulomb_smoothing_rad_s)
        - params.viscous_nm_s_rad * qd
        - params.stiffness_nm_rad * (q - params.rest_angle_rad)
        + tau
        + tau_h_nm
    ) / params.inertia_kgm2


def plant_step(
    params: PlantParams,
    state: PlantState,
    tau_nm: float,
    tau_h_nm: float,
    dt_s: float,
    substeps: int = 4,
) -> PlantState:
    """Advance the plant by ``dt_s`` with ``substeps`` semi-implicit Euler steps.

    Args:
        params: Plant parameters.
        state: State at the start of the period.
        tau_nm: Actuator torque command (saturated here at the actuator limit).
        tau_h_nm: Wearer's muscular torque, held over the period.
        dt_s: Control period.
        substeps: Integration sub-steps per period.

    Returns:
        The state at the end of the period.
    """
    limit = params.torque_limit_nm
    tau = limit if tau_nm > limit else (-limit if tau_nm < -limit else tau_nm)
    h = dt_s / substeps
    inv_j = 1.0 / params.inertia_kgm2
    tau_g = params.gravity_torque_nm
    a_c = params.coulomb_nm
    b = params.viscous_nm_s_rad
    k = params.stiffness_nm_rad
    q_r = params.rest_angle_rad
    drive = tau + tau_h_nm
    q, qd = state
    cos = math.cos
    if params.stick_slip:
        v_stick = params.stick_velocity_rad_s
        for _ in range(substeps):
            applied = drive - tau_g * cos(q) - k * (q - q_r)
            if abs(qd) < v_stick and abs(applied) <= a_c:
                qd = 0.0
            else:
                direction = qd if qd != 0.0 else applied
                friction = a_c if direction > 0 else -a_c
                qd_new = qd + h * inv_j * (applied - friction - b * qd)
                # Friction cannot reverse the motion within one sub-step.
                if qd != 0.0 and qd * qd_new < 0.0 and abs(applied) <= a_c:
                    qd_new = 0.0
                qd = qd_new
            q += h * qd
        return PlantState(q, qd)
    tanh = math.tanh
    inv_eps = 1.0 / params.coulomb_smoothing_rad_s
    for _ in range(substeps):
        qd += h * inv_j * (drive - tau_g * cos(q) - a_c * tanh(qd * inv_eps) - b * qd - k * (q - q_r))
        q += h * qd
    return PlantState(q, qd)


def resting_angle_rad(params: PlantParams) -> float:
    """Angle where gravity and passive stiffness balance (the relaxed, seated leg).

    Solves ``tau_g cos(q) + K (q - q_r) = 0`` on [-pi, 0] by bisection; -pi/2 (hanging)
    when there is no root there.
    """

    def net(q: float) -> float:
        return -params.gravity_torque_nm * math.cos(q) - params.stiffness_nm_rad * (q - params.rest_angle_rad)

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


def static_torque_nm(params: PlantParams, angle_rad: float) -> float:
    """Actuator torque that holds the leg still at ``angle_rad`` (gravity plus stiffness)."""
    return params.gravity_torque_nm * math.cos(angle_rad) + params.stiffness_nm_rad * (
        angle_rad - params.rest_angle_rad
    )


@dataclass(frozen=True, slots=True)
class EncoderParams:
    """Measurement model of the bench.

    The default, 2^17 counts per joint revolution, is a 14-bit encoder on the motor side
    of a 9:1 reduction (as on an AK80-9); a coarser encoder makes the derivative term
    ripple by Kd * (2 pi / counts) / T per count.

    Attributes:
        counts_per_rev: Encoder counts per revolution at the joint (0 disables
            quantisation).
        velocity_cutoff_hz: First-order low-pass on the differentiated velocity
            (0 disables the filter: plain backward difference).
    """

    counts_per_rev: int = 131072
    velocity_cutoff_hz: float = 0.0

    def __post_init__(self) -> None:
        require_non_negative("counts_per_rev", self.counts_per_rev)
        require_non_negative("velocity_cutoff_hz", self.velocity_cutoff_hz)

    @property
    def resolution_rad(self) -> float:
        """Angle of one encoder count (0 when quantisation is off)."""
        return 2.0 * math.pi / self.counts_per_rev if self.counts_per_rev else 0.0


class MeasurementState(NamedTuple):
    """Memory of the velocity estimator."""

    angle_rad: float
    velocity_rad_s: float


class Measurement(NamedTuple):
    """What the controller sees."""

    angle_rad: float
    velocity_rad_s: float


def quantise(params: EncoderParams, angle_rad: float) -> float:
    """The angle the encoder reports for a true ``angle_rad``."""
    res = params.resolution_rad
    if res == 0.0 or not math.isfinite(angle_rad):
        return angle_rad
    return math.floor(angle_rad / res + 0.5) * res


def measure_init(params: EncoderParams, angle_rad: float) -> MeasurementState:
    """Estimator state for a joint at rest at ``angle_rad``."""
    return MeasurementState(quantise(params, angle_rad), 0.0)


def measure_step(
    params: EncoderParams, state: MeasurementState, angle_rad: float, dt_s: float
) -> tuple[MeasurementState, Measurement]:
    """Quantise the angle and differentiate it (backward difference, optional low-pass).

    Args:
        params: Encoder model.
        state: Previous measured angle and velocity estimate.
        angle_rad: Angle reported by the sensor (true angle for a simulation, already
            quantised for a real encoder).
        dt_s: Sample period.
    """
    q_meas = quantise(params, angle_rad)
    raw = (q_meas - state.angle_rad) / dt_s
    cutoff = params.velocity_cutoff_hz
    if cutoff > 0.0:
        alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff))
        vel = state.velocity_rad_s + alpha * (raw - state.velocity_rad_s)
    else:
        vel = raw
    return MeasurementState(q_meas, vel), Measurement(q_meas, vel)
