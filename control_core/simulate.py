"""Closed-loop batch simulation: any controller on any subject and trajectory.

The loop is the one the real-time runner runs, without a clock: measurement ->
controller -> plant, once per sample time, with the wearer's torque as a disturbance.
Everything is pure Python over the pure step functions; a 10-minute session at 1 kHz
takes a few seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from control_core.contract import GAIN_LIMIT_FLAGS, PERIOD_S, SAMPLE_FIELDS, SampleFlag, error_rad, gain_limit_names
from control_core.controllers import ControllerOutput, ControllerParams, initial_state, step_function
from control_core.plant import (
    EncoderParams,
    Measurement,
    PlantParams,
    PlantState,
    measure_init,
    measure_step,
    plant_step,
)
from control_core.reflex import ReflexParams, ReflexState, reflex_init, reflex_step
from control_core.trajectories import Trajectory
from control_core.wearer import RELAXED, WearerParams, WearerState, wearer_step

FloatArray = npt.NDArray[np.float64]

SIMULATION_FIELDS: tuple[str, ...] = ("q_true_rad", "qd_true_rad_s", "emg_mv")
"""What a simulation knows besides the sample row: the true joint state and the wearer's EMG."""

SERIES_COLUMNS: tuple[str, ...] = SAMPLE_FIELDS + SIMULATION_FIELDS
"""Columns of :attr:`SimulationResult.series`, in CSV order: the loop's sample row
(:data:`~control_core.contract.SAMPLE_FIELDS`, ``q_rad`` and ``qd_rad_s`` measured, as
a session records them) followed by :data:`SIMULATION_FIELDS`."""


@dataclass(frozen=True)
class SimulationResult:
    """Time series of one closed-loop run (arrays of equal length, one row per step)."""

    series: dict[str, FloatArray]
    dt_s: float
    controller: ControllerParams
    plant: PlantParams
    gain_limit_hits: dict[str, int] = field(default_factory=dict)

    def __getitem__(self, name: str) -> FloatArray:
        return self.series[name]

    @property
    def true_error_rad(self) -> FloatArray:
        """``q_des - q`` on the true angle (what the paper's figures measure)."""
        return error_rad(self.series["q_des_rad"], self.series["q_true_rad"])

    def rmse_rad(self, t_from_s: float = 0.0) -> float:
        """Root-mean-square true tracking error from ``t_from_s`` on."""
        mask = self.series["t_s"] >= t_from_s
        return float(np.sqrt(np.mean(self.true_error_rad[mask] ** 2)))

    def limit_hits(self, gain: str) -> FloatArray:
        """1 where a gain limit held ``gain`` (``kp``, ``ki``, ``kd``), else 0."""
        bit = dict(GAIN_LIMIT_FLAGS)[gain]
        held: FloatArray = ((self.series["flags"].astype(np.int64) & int(bit)) != 0).astype(np.float64)
        return held

    def max_abs_torque_nm(self) -> float:
        """Largest commanded torque magnitude."""
        return float(np.max(np.abs(self.series["tau_nm"])))


def _wearer_torque(
    wearer: WearerParams,
    wstate: WearerState,
    reflex: ReflexParams | None,
    rstate: ReflexState | None,
    pstate: PlantState,
    t_s: float,
    dt_s: float,
) -> tuple[WearerState, ReflexState | None, float, float]:
    """The wearer's torque of one step (model plus stretch reflex); returns the states, torque (N m) and EMG (mV)."""
    wstate, wout = wearer_step(wearer, wstate, t_s, dt_s)
    tau_h = wout.torque_nm
    if reflex is not None and rstate is not None:
        rstate, tau_r = reflex_step(reflex, rstate, pstate.angle_rad, pstate.velocity_rad_s, dt_s)
        tau_h += tau_r
    return wstate, rstate, tau_h, wout.emg_mv


def _row(
    k: int,
    t_s: float,
    q_des_rad: float,
    meas: Measurement,
    out: ControllerOutput,
    tau_h_nm: float,
    flags: int,
    true_state: PlantState,
    emg_mv: float,
) -> tuple[float, ...]:
    """One row of :data:`SERIES_COLUMNS`."""
    return (
        k,
        t_s,
        q_des_rad,
        meas.angle_rad,
        meas.velocity_rad_s,
        out.torque_nm,
        out.proxy_rad,
        out.kp,
        out.ki,
        out.kd,
        tau_h_nm,
        flags,
        true_state.angle_rad,
        true_state.velocity_rad_s,
        emg_mv,
    )


def simulate(
    plant: PlantParams,
    controller: ControllerParams,
    trajectory: Trajectory,
    *,
    dt_s: float = PERIOD_S,
    duration_s: float | None = None,
    wearer: WearerParams = RELAXED,
    encoder: EncoderParams | None = None,
    initial_angle_rad: float | None = None,
    initial_velocity_rad_s: float = 0.0,
    substeps: int = 4,
    reflex: ReflexParams | None = None,
) -> SimulationResult:
    """Run ``controller`` on ``plant`` tracking ``trajectory``.

    Args:
        plant: Plant parameters (eq. 1).
        controller: Law and its parameters.
        trajectory: Desired angle.
        dt_s: Control period (the plant takes ``substeps`` steps within it).
        duration_s: Simulated time; the trajectory's duration when None.
        wearer: Wearer torque model (relaxed by default).
        encoder: Measurement model (default 2^17 counts/rev, backward difference).
        initial_angle_rad: Starting angle; the trajectory's start when None.
        initial_velocity_rad_s: Starting velocity (0: the leg starts at rest).
        substeps: Plant integration sub-steps per period.
        reflex: The wearer's stretch reflex (driven by the true velocity), added to
            the wearer torque; None: no reflex.

    Returns:
        The time series (:data:`SERIES_COLUMNS`); the measurement of step k is taken
        before the torque of step k is applied, as on the bench. ``tau_nm`` is the
        law's output (the plant saturates it at its own limit).
    """
    duration = trajectory.duration_s if duration_s is None else duration_s
    n = round(duration / dt_s) + 1
    enc = encoder or EncoderParams()
    q0 = trajectory.position(0.0) if initial_angle_rad is None else initial_angle_rad
    pstate = PlantState(q0, initial_velocity_rad_s)
    mstate = measure_init(enc, q0)
    cstate = initial_state(controller)
    wstate = WearerState(0.0)
    rstate = reflex_init(reflex, dt_s) if reflex is not None else None
    step = step_function(controller.kind)
    rows = np.empty((n, len(SERIES_COLUMNS)), dtype=np.float64)
    hits = {"kp": 0, "ki": 0, "kd": 0}
    position = trajectory.position
    saturated = int(SampleFlag.TORQUE_SATURATED)
    for k in range(n):
        t = k * dt_s
        mstate, meas = measure_step(enc, mstate, pstate.angle_rad, dt_s)
        q_des = position(t)
        cstate, out = step(controller, cstate, q_des, meas.angle_rad, dt_s)
        wstate, rstate, tau_h, emg_mv = _wearer_torque(wearer, wstate, reflex, rstate, pstate, t, dt_s)
        flags = out.limit_bits | (saturated if out.saturated else 0)
        rows[k] = _row(k, t, q_des, meas, out, tau_h, flags, pstate, emg_mv)
        for name in gain_limit_names(out.limit_bits) if out.limit_bits else ():
            hits[name] += 1
        pstate = plant_step(plant, pstate, out.torque_nm, tau_h, dt_s, substeps)
        if not (math.isfinite(pstate.angle_rad) and math.isfinite(pstate.velocity_rad_s)):
            raise FloatingPointError(f"simulation diverged at t = {t:.3f} s")
    series = {name: rows[:, i].copy() for i, name in enumerate(SERIES_COLUMNS)}
    return SimulationResult(series=series, dt_s=dt_s, controller=controller, plant=plant, gain_limit_hits=hits)
