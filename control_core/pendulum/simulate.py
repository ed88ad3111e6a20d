"""Offline pendulum-test session: the protocol on the simulated leg, as sample rows.

Each tick does what the real-time loop does, without a clock: encoder measurement
(optionally with Gaussian noise before quantisation) -> :func:`pendulum_step` -> the
safety supervisor (range of motion and velocity of the swing, e-stop) -> the torque
written, clamped at the actuator limit (optionally applied one or more ticks later) ->
the true plant (:func:`~control_core.plant.plant_step`) with the wearer's stretch
reflex (:mod:`control_core.reflex`) as ``tau_h``.

The rows follow :data:`~control_core.contract.SAMPLE_FIELDS`; the phase is in
the flag bits of :mod:`control_core.pendulum.marking` and also in the ``phase`` and
``trial`` arrays. A 10 s trial simulates in well under a second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from control_core.contract import PERIOD_S, SAMPLE_FIELDS, SampleFlag
from control_core.pendulum.controller import PendulumCommand, pendulum_init, pendulum_step
from control_core.pendulum.marking import phase_flags
from control_core.pendulum.protocol import PendulumProtocol
from control_core.pendulum.recorded import columns_from_rows
from control_core.plant import EncoderParams, PlantParams, PlantState, measure_init, measure_step, plant_step
from control_core.reflex import RELAXED_REFLEX, ReflexParams, reflex_init, reflex_step
from control_core.safety import SafetyLimits, SafetySupervisor
from control_core.validation import ParameterError, require_non_negative, require_positive

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def rest_angle_rad(plant: PlantParams) -> float:
    """Angle where gravity and passive stiffness balance (no friction, no torque).

    ``tau_g cos q + K (q - q_r) = 0`` has exactly one root in (-pi, 0) because the
    left side increases strictly there; it is found by bisection.
    """
    lo, hi = -math.pi, 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if plant.gravity_torque_nm * math.cos(mid) + plant.stiffness_nm_rad * (mid - plant.rest_angle_rad) > 0.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class PendulumSimConfig:
    """The simulated leg, sensor and actuator of an offline pendulum session.

    Attributes:
        plant: True plant (eq. 1).
        model: The controller's model (feed-forward of the lift and hold); the true
            plant when None.
        encoder: Measurement model.
        reflex: The wearer's stretch reflex (none by default).
        noise_rad: Standard deviation of Gaussian angle noise before quantisation.
        actuator_delay_ticks: Ticks between writing a torque and its taking effect.
        dt_s: Loop period.
        substeps: Plant integration sub-steps per period.
        seed: Seed of the noise generator.
        safety: Base safety limits; the protocol's swing range and speed limit replace
            their range of motion and velocity limit.
        estop_at_s: Press the e-stop at this time (None: never).
        initial_angle_rad: Starting angle; the plant's static rest angle when None.
    """

    plant: PlantParams
    model: PlantParams | None = None
    encoder: EncoderParams = field(default_factory=EncoderParams)
    reflex: ReflexParams = RELAXED_REFLEX
    noise_rad: float = 0.0
    actuator_delay_ticks: int = 0
    dt_s: float = PERIOD_S
    substeps: int = 4
    seed: int = 0
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    estop_at_s: float | None = None
    initial_angle_rad: float | None = None

    def __post_init__(self) -> None:
        require_non_negative("noise_rad", self.noise_rad)
        if isinstance(self.actuator_delay_ticks, bool) or not 0 <= self.actuator_delay_ticks <= 50:
            raise ParameterError(
                "actuator_delay_ticks", f"must be an integer in [0, 50], got {self.actuator_delay_ticks!r}"
            )
        require_positive("dt_s", self.dt_s)
        if isinstance(self.substeps, bool) or not 1 <= self.substeps <= 100:
            raise ParameterError("substeps", f"must be an integer in [1, 100], got {self.substeps!r}")
        if self.estop_at_s is not None:
            require_non_negative("estop_at_s", self.estop_at_s)


@dataclass(frozen=True)
class PendulumRecording:
    """Samples of one offline pendulum session.

    Attributes:
        columns: One array per :data:`SAMPLE_FIELDS` name (``tick`` and ``flags`` int).
        phase: Phase code of every sample (:class:`PendulumPhase` values).
        trial: 0-based trial index of every sample.
        true_angle_rad: True (unmeasured) angle at every sample.
        outcome: "completed", or "faulted" when the supervisor stopped it.
        reason: The supervisor's reason when faulted.
    """

    columns: dict[str, npt.NDArray[Any]]
    phase: IntArray
    trial: IntArray
    true_angle_rad: FloatArray
    outcome: str
    reason: str = ""

    def __len__(self) -> int:
        return len(self.phase)

    def rows(self) -> list[tuple[Any, ...]]:
        """Sample tuples in :data:`SAMPLE_FIELDS` order (for ``SessionStore.append_samples``)."""
        cols = [self.columns[name].tolist() for name in SAMPLE_FIELDS]
        return list(zip(*cols, strict=True))


class _Actuator:
    """Clamp at the limit and delay by whole ticks."""

    def __init__(self, limit_nm: float, delay_ticks: int) -> None:
        self.limit_nm = limit_nm
        self.pending = [0.0] * delay_ticks

    def write(self, torque_nm: float) -> tuple[float, float, bool]:
        """Returns (written, applied this tick, saturated)."""
        lim = self.limit_nm
        written = lim if torque_nm > lim else (-lim if torque_nm < -lim else torque_nm)
        if not self.pending:
            return written, written, written != torque_nm
        self.pending.append(written)
        return written, self.pending.pop(0), written != torque_nm


def simulate_pendulum(protocol: PendulumProtocol, config: PendulumSimConfig) -> PendulumRecording:
    """Run every trial of ``protocol`` on the simulated leg of ``config``.

    Returns:
        The recording; it ends on the first tick of phase DONE, or when the safe stop
        started by a supervisor trip (or the e-stop) has brought the torque to zero.
    """
    plant, dt = config.plant, config.dt_s
    model = config.model or plant
    q0 = rest_angle_rad(plant) if config.initial_angle_rad is None else config.initial_angle_rad
    pstate = PlantState(q0, 0.0)
    mstate = measure_init(config.encoder, q0)
    rstate = reflex_init(config.reflex, dt)
    state = pendulum_init(0.0, mstate.angle_rad)
    supervisor = SafetySupervisor(protocol.safety_limits(config.safety))
    actuator = _Actuator(plant.torque_limit_nm, config.actuator_delay_ticks)
    rng = np.random.default_rng(config.seed)
    rows: list[tuple[float, ...]] = []
    true_q: list[float] = []
    marks: list[tuple[int, int]] = []
    outcome, reason, torque = "completed", "", 0.0
    cmd: PendulumCommand | None = None
    max_ticks = round(_protocol_bound_s(protocol) / dt)
    for k in range(max_ticks):
        t = k * dt
        noisy = pstate.angle_rad + (rng.normal(0.0, config.noise_rad) if config.noise_rad > 0.0 else 0.0)
        mstate, meas = measure_step(config.encoder, mstate, noisy, dt)
        if not supervisor.tripped:
            state, cmd = pendulum_step(protocol, model, state, t, meas.angle_rad, meas.velocity_rad_s, dt)
            if cmd.done:
                break
            torque = cmd.torque_nm
            gains = (protocol.kp_nm_rad + protocol.kd_nm_s_rad) * cmd.authority
            trip = supervisor.check(t, meas.angle_rad, meas.velocity_rad_s, True, 0, cmd.q_des_rad, torque, gains, 0)
            if config.estop_at_s is not None and t >= config.estop_at_s:
                supervisor.trip("e-stop pressed", t, torque, estop=True)
            elif trip is not None:
                supervisor.trip(trip, t, torque)
        assert cmd is not None
        flags = phase_flags(cmd.phase)
        if supervisor.tripped:
            torque, finished = supervisor.safe_stop_torque(t, meas.velocity_rad_s)
            flags |= SampleFlag.SAFE_STOP
            outcome, reason = "faulted", supervisor.reason
            if finished:
                break
        written, applied, saturated = actuator.write(torque)
        if saturated:
            flags |= SampleFlag.TORQUE_SATURATED
        rstate, tau_h = reflex_step(config.reflex, rstate, pstate.angle_rad, pstate.velocity_rad_s, dt)
        kp, kd = protocol.kp_nm_rad * cmd.authority, protocol.kd_nm_s_rad * cmd.authority
        q_des = cmd.q_des_rad
        rows.append((k, t, q_des, meas.angle_rad, meas.velocity_rad_s, written, q_des, kp, 0.0, kd, tau_h, flags))
        marks.append((int(cmd.phase), cmd.trial))
        true_q.append(pstate.angle_rad)
        pstate = plant_step(plant, pstate, applied, tau_h, dt, config.substeps)
    return _recording(rows, marks, true_q, outcome, reason)


def _protocol_bound_s(protocol: PendulumProtocol) -> float:
    """An upper bound of the session's duration (moves of at most pi rad)."""
    move = max(protocol.min_move_time_s, 1.875 * math.pi / protocol.max_lift_speed_rad_s)
    per_trial = 2 * move + protocol.hold_s + protocol.max_release_s + protocol.rest_s + 1.0
    return protocol.trials * per_trial + 1.0


def _recording(
    rows: list[tuple[float, ...]], marks: list[tuple[int, int]], true_q: list[float], outcome: str, reason: str
) -> PendulumRecording:
    columns = columns_from_rows(rows)
    mark = np.asarray(marks, dtype=np.int64).reshape(-1, 2)
    return PendulumRecording(columns, mark[:, 0].copy(), mark[:, 1].copy(), np.asarray(true_q), outcome, reason)
