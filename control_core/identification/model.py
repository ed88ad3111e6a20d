"""The model that is fitted: eq. 1 (plus an optional stretch reflex), simulated fast.

``J q'' = -tau_g cos q - A tanh(q'/eps) - B q' - K (q - q_r) + tau + tau_reflex``

or, with stick-slip friction (:data:`FRICTION_MODELS`), ``A sgn(q')`` while the joint
moves and a joint that sticks when it slows below a small speed while the net torque
is within A (as :func:`control_core.plant.plant_step` with ``stick_slip``).

The parameter vector is :data:`PARAM_NAMES` (SI units), optionally followed by
:data:`REFLEX_NAMES` (gain in N m s/rad and threshold in rad/s of the reflex of
:mod:`control_core.reflex`; its delay and activation time stay fixed). The simulator
is semi-implicit Euler with ``substeps`` steps per sample, the torque held over each
sample, and the reflex stepped once per sample on the simulated state, as in the
offline pendulum session (the loops: :mod:`control_core.identification.simulator`).
Sample ``k`` of the output is the angle at ``t_k``, before the torque of sample ``k``
acts.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from control_core.identification.simulator import simulate
from control_core.reflex import ReflexParams

FloatArray = npt.NDArray[np.float64]

PARAM_NAMES: tuple[str, ...] = ("J", "tau_g", "A", "B", "K", "q_r")
"""Parameters of eq. 1, in the paper's symbols."""

REFLEX_NAMES: tuple[str, ...] = ("reflex_gain", "reflex_threshold")
"""Reflex parameters fitted on request."""

PARAM_UNITS: dict[str, str] = {
    "J": "kg m^2",
    "tau_g": "N m",
    "A": "N m",
    "B": "N m s/rad",
    "K": "N m/rad",
    "q_r": "rad",
    "reflex_gain": "N m s/rad",
    "reflex_threshold": "rad/s",
}

LOWER_BOUNDS: dict[str, float] = {
    "J": 1e-3,
    "tau_g": 0.0,
    "A": 0.0,
    "B": 0.0,
    "K": 0.0,
    "q_r": -math.pi,
    "reflex_gain": 0.0,
    "reflex_threshold": 0.0,
}
UPPER_BOUNDS: dict[str, float] = {
    "J": 10.0,
    "tau_g": 200.0,
    "A": 20.0,
    "B": 50.0,
    "K": 100.0,
    "q_r": math.pi,
    "reflex_gain": 50.0,
    "reflex_threshold": 5.0,
}

FRICTION_MODELS: tuple[str, ...] = ("smooth", "stick-slip")
"""The model's Coulomb friction near rest: ``smooth`` (``A tanh(q'/eps)``, a joint that
creeps towards its rest) or ``stick-slip`` (a joint that stops and sticks short of it,
as a real joint with static friction does)."""

DIVERGED_RAD = 1e3
"""Angle magnitude at which a candidate model counts as diverged (the rest is filled)."""


def reflex_with(base: ReflexParams, gain_nm_s_rad: float, threshold_rad_s: float) -> ReflexParams:
    """``base`` with a new gain and threshold (kept within the reflex's valid domain)."""
    return replace(base, gain_nm_s_rad=max(0.0, gain_nm_s_rad), threshold_rad_s=max(0.0, threshold_rad_s))


def simulate_angles(
    params: dict[str, float],
    q0_rad: float,
    v0_rad_s: float,
    torque_nm: FloatArray,
    dt_s: float,
    *,
    substeps: int = 1,
    coulomb_smoothing_rad_s: float = 0.02,
    reflex: ReflexParams | None = None,
    stick_velocity_rad_s: float = 0.0,
) -> FloatArray:
    """Simulated angle at every sample of a segment.

    Args:
        params: Values of :data:`PARAM_NAMES` (and of :data:`REFLEX_NAMES` when
            ``reflex`` is given).
        q0_rad: Angle at the first sample.
        v0_rad_s: Velocity at the first sample.
        torque_nm: Torque acting over each sample.
        dt_s: Sample period.
        substeps: Integration steps per sample.
        coulomb_smoothing_rad_s: eps of ``tanh(q'/eps)``.
        reflex: Reflex whose delay and activation are used (gain and threshold from
            ``params``); None for the passive model.
        stick_velocity_rad_s: 0 for the smooth friction ``A tanh(q'/eps)``; above 0,
            stick-slip friction: below this speed the joint sticks while the net torque
            is within A.

    Returns:
        The angles; a diverging candidate's remaining samples are set to
        :data:`DIVERGED_RAD`.
    """
    h = dt_s / substeps
    coefficients = (
        1.0 / params["J"],
        params["tau_g"],
        params["A"],
        params["B"],
        params["K"],
        params["q_r"],
        h,
        1.0 / coulomb_smoothing_rad_s,
        stick_velocity_rad_s,
    )
    if reflex is None:
        return simulate(coefficients, None, 0, q0_rad, v0_rad_s, torque_nm, substeps, DIVERGED_RAD)
    r = reflex_with(reflex, params["reflex_gain"], params["reflex_threshold"])
    decay = math.exp(-dt_s / r.activation_time_s) if r.activation_time_s > 0.0 else 0.0
    drive = (r.gain_nm_s_rad, r.threshold_rad_s, r.max_torque_nm, decay)
    return simulate(coefficients, drive, r.delay_ticks(dt_s), q0_rad, v0_rad_s, torque_nm, substeps, DIVERGED_RAD)
